//! The safety state machine (SPEC sections 7, 8): owns the controller's state and every
//! transition of it, and so what the drives are told each cycle. The real-time loop feeds
//! it frames, time and operator events and asks it for the controlword; it never sets the
//! state itself.
//!
//! ```text
//! init -> enabling (NMT start, SDO 0x6060 = 8, controlword 0x06 -> 0x07 -> 0x0F,
//!         every statusword operation enabled) -> holding <-> running
//! holding -> running: a command not ignored since a stop or a fault, within the command timeout
//! running -> holding: operator stop, or no command for longer than the command timeout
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
//! Plain state, fed with decoded messages and the time: it must never read a clock, touch
//! the bus or allocate (it runs on the real-time thread).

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

/// The steps of enabling, each with the controlword it sends (if any).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EnablePhase {
    /// Sending NMT start (one cycle, no SYNC / RPDO1).
    Nmt,
    /// Waiting for every SDO 0x6060 = 8 answer (no SYNC / RPDO1).
    Sdo,
    /// Controlword 0x80 (fault reset) until every drive is switch on disabled.
    FaultReset,
    /// Controlword 0x06 until every drive is ready to switch on.
    Shutdown,
    /// Controlword 0x07 until every drive is switched on.
    SwitchOn,
    /// Controlword 0x0F until every drive is operation enabled.
    Enable,
}

/// The steps of shutting down.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StopPhase {
    /// Holding before disabling, [`STOP_HOLD_CYCLES`] cycles; with quick stop (0x02) when
    /// shutdown began in `fault`, else enable operation (0x0F).
    Hold {
        /// Shutdown began in `fault`.
        after_fault: bool,
    },
    /// Controlword 0x06 until every drive is ready to switch on (or disabled, or in fault).
    Shutdown,
    /// Controlword 0x00 until every drive is switch on disabled (or in fault).
    Disable,
    /// Shut down, nothing more to send.
    Done,
}

/// Where the machine is: the telemetry [`State`] with the step it is in, so that no
/// state carries a step that does not belong to it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Waiting for a sign of life from every drive.
    Init,
    /// Bringing the drives to operation enabled.
    Enabling(EnablePhase),
    /// Enabled, targets held.
    Holding,
    /// Enabled, following commands.
    Running,
    /// Quick stop to every drive until a reset.
    Fault,
    /// Shutting down, or shut down.
    Stopped(StopPhase),
}

impl Mode {
    /// The state telemetry reports for this mode.
    pub fn state(self) -> State {
        match self {
            Mode::Init => State::Init,
            Mode::Enabling(_) => State::Enabling,
            Mode::Holding => State::Holding,
            Mode::Running => State::Running,
            Mode::Fault => State::Fault,
            Mode::Stopped(_) => State::Stopped,
        }
    }
}

/// How long one enabling step may take before `enable_failed` [ns].
pub const PHASE_TIMEOUT_NS: u64 = 500_000_000;
/// How long an SDO answer may take before the request is sent again [ns].
pub const SDO_RETRY_NS: u64 = 100_000_000;
/// Most SDO 0x6060 = 8 requests per drive before `enable_failed` [requests].
pub const SDO_TRIES: u32 = 3;
/// Cycles of holding at shutdown before controlword 0x06 [cycles].
pub const STOP_HOLD_CYCLES: u64 = 10;
/// How long each shutdown step (0x06, then 0x00) waits for the drives before going on [ns].
pub const STOP_STEP_TIMEOUT_NS: u64 = PHASE_TIMEOUT_NS / 5;
/// Fewest cycles controlword 0x00 is sent at shutdown, even to drives already disabled [cycles].
pub const STOP_DISABLE_CYCLES: u64 = 3;
/// Silence that is a lost heartbeat, in heartbeat periods [periods].
pub const HEARTBEAT_PERIODS: u64 = 3;
/// Nanoseconds per millisecond [ns/ms].
const NS_PER_MS: u64 = 1_000_000;

/// One frame the machine wants sent this cycle besides SYNC and RPDO1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// NMT start to every drive.
    NmtStart,
    /// SDO 0x6060 = 8 to every drive.
    SdoCsp,
}

/// What an operator event did between holding and running.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunChange {
    /// No change.
    Unchanged,
    /// Holding -> running: the caller applies the command now.
    Started,
    /// Running -> holding: the caller freezes the targets where they are.
    Held,
}

/// The limits a configuration sets; they may change while the drives are enabled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Heartbeat period [ms].
    pub heartbeat_ms: u32,
    /// Following error limit [counts].
    pub following_error_limit: u32,
    /// No command for longer than this: running -> holding [ns].
    pub command_timeout_ns: u64,
}

/// The safety state machine: owns the state and every transition; see the module documentation.
#[derive(Clone, Debug)]
pub struct Safety {
    /// Current state and step.
    mode: Mode,
    /// When the current mode began [ns].
    since_ns: u64,
    /// Cycle the current mode began.
    since_seq: u64,
    /// The drives, in tendon order (the first `n` are used).
    drives: [DriveTrack; N_MAX],
    /// Number of drives.
    n: usize,
    /// Faults since the last successful enable.
    faults: FaultList,
    /// Silence that is a lost heartbeat: [`HEARTBEAT_PERIODS`] heartbeat periods [ns].
    heartbeat_timeout_ns: u64,
    /// Following error limit [counts].
    following_error_limit: u32,
    /// No command for longer than this: running -> holding [ns].
    command_timeout_ns: u64,
    /// Time the latest operator command was read [ns].
    last_command_ns: u64,
    /// SDO 0x6060 = 8 requests sent in this enabling [requests].
    sdo_tries: u32,
    /// When the latest SDO request (or NMT start) was sent [ns].
    sdo_sent_ns: u64,
    /// NMT start and CSP mode are done and no drive has rebooted since.
    configured: bool,
    /// Enabling after an operator reset (passes through fault reset).
    resetting: bool,
}

impl Safety {
    /// A machine for drives `nodes` (tendon order) under `limits`, starting at time `now_ns` [ns].
    pub fn new(nodes: &[u8], limits: Limits, now_ns: u64) -> Safety {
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
        let mut s = Safety {
            mode: Mode::Init,
            since_ns: now_ns,
            since_seq: 0,
            drives,
            n: nodes.len(),
            faults: FaultList::default(),
            heartbeat_timeout_ns: 0,
            following_error_limit: 0,
            command_timeout_ns: 0,
            last_command_ns: now_ns,
            sdo_tries: 0,
            sdo_sent_ns: 0,
            configured: false,
            resetting: false,
        };
        s.set_limits(limits);
        s
    }

    /// Apply new limits (a configuration swap).
    pub fn set_limits(&mut self, limits: Limits) {
        self.heartbeat_timeout_ns = HEARTBEAT_PERIODS * u64::from(limits.heartbeat_ms) * NS_PER_MS;
        self.following_error_limit = limits.following_error_limit;
        self.command_timeout_ns = limits.command_timeout_ns;
    }

    /// The state as telemetry names it.
    pub fn state(&self) -> State {
        self.mode.state()
    }

    /// The state with its enabling or shutdown step.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// What the master knows of every drive, in tendon order.
    pub fn drives(&self) -> &[DriveTrack] {
        &self.drives[..self.n]
    }

    /// What the master knows of drive `i` (tendon order; panics beyond the drive count).
    pub fn drive(&self, i: usize) -> &DriveTrack {
        &self.drives()[i]
    }

    /// The faults since the last successful enable, oldest first.
    pub fn faults(&self) -> &FaultList {
        &self.faults
    }

    fn index(&self, node: u8) -> Option<usize> {
        self.drives[..self.n].iter().position(|d| d.node == node)
    }

    fn go(&mut self, mode: Mode, now_ns: u64, seq: u64) {
        self.mode = mode;
        self.since_ns = now_ns;
        self.since_seq = seq;
    }

    /// Record a fault and enter `fault` (from any state but `stopped`).
    pub fn raise(&mut self, kind: FaultKind, node: u8, code: u32, seq: u64, now_ns: u64) {
        if matches!(self.mode, Mode::Stopped(_)) {
            return;
        }
        self.faults.push(FaultRecord { kind, node, code, seq });
        if self.mode != Mode::Fault {
            self.go(Mode::Fault, now_ns, seq);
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
                let watching =
                    !matches!(self.mode, Mode::Stopped(_) | Mode::Init | Mode::Enabling(EnablePhase::FaultReset));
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
        if matches!(self.mode, Mode::Stopped(_)) {
            return;
        }
        for i in 0..self.n {
            let d = self.drives[i];
            if now_ns.saturating_sub(d.last_life_ns) > self.heartbeat_timeout_ns {
                self.raise(FaultKind::HeartbeatLost, d.node, 0, seq, now_ns);
            }
            if self.state().enabled() && d.has_tpdo && d.tpdo_seq == seq {
                let e = (i64::from(targets[i]) - i64::from(d.position)).unsigned_abs();
                if e > u64::from(self.following_error_limit) {
                    self.raise(FaultKind::FollowingError, d.node, e.min(u64::from(u32::MAX)) as u32, seq, now_ns);
                }
            }
        }
    }

    /// An operator command was read at `now_ns` [ns] (an ignored one too: the operator is there).
    pub fn command_arrived(&mut self, now_ns: u64) {
        self.last_command_ns = now_ns;
    }

    /// Holding <-> running by the operator's commands at `now_ns` [ns]: holding with
    /// `new_command` (one not ignored since a stop or a fault) read within the command
    /// timeout starts running; running with no command for longer than the timeout holds.
    pub fn follow_commands(&mut self, new_command: bool, now_ns: u64, seq: u64) -> RunChange {
        let live = now_ns.saturating_sub(self.last_command_ns) <= self.command_timeout_ns;
        match self.mode {
            Mode::Holding if new_command && live => {
                self.go(Mode::Running, now_ns, seq);
                RunChange::Started
            }
            Mode::Running if !live => {
                self.go(Mode::Holding, now_ns, seq);
                RunChange::Held
            }
            _ => RunChange::Unchanged,
        }
    }

    /// Operator stop: running -> holding; ignored in any other state.
    pub fn stop(&mut self, now_ns: u64, seq: u64) -> RunChange {
        if self.mode == Mode::Running {
            self.go(Mode::Holding, now_ns, seq);
            RunChange::Held
        } else {
            RunChange::Unchanged
        }
    }

    /// Operator reset: from `fault` back through enabling (fault reset 0x80, then
    /// 0x06 -> 0x07 -> 0x0F; first NMT start and CSP mode again if the drives were never
    /// configured or one rebooted); ignored in any other state.
    pub fn reset(&mut self, now_ns: u64, seq: u64) {
        if self.mode == Mode::Fault {
            self.resetting = true;
            if self.configured {
                self.go(Mode::Enabling(EnablePhase::FaultReset), now_ns, seq);
            } else {
                for d in &mut self.drives[..self.n] {
                    d.csp = false;
                }
                self.go(Mode::Init, now_ns, seq);
            }
        }
    }

    /// Shutdown: hold, then disable (0x06, then 0x00); straight to done when no controlword
    /// was being sent yet (init, NMT start, SDO); ignored once stopped.
    pub fn shutdown(&mut self, now_ns: u64, seq: u64) {
        let next = match self.mode {
            Mode::Stopped(_) => return,
            Mode::Init | Mode::Enabling(EnablePhase::Nmt | EnablePhase::Sdo) => StopPhase::Done,
            m => StopPhase::Hold { after_fault: m == Mode::Fault },
        };
        self.go(Mode::Stopped(next), now_ns, seq);
    }

    fn all(&self, want: DriveState) -> bool {
        self.drives[..self.n].iter().all(|d| d.state() == Some(want))
    }

    fn first_not(&self, want: DriveState) -> &DriveTrack {
        self.drives[..self.n].iter().find(|d| d.state() != Some(want)).unwrap_or(&self.drives[0])
    }

    /// One enabling step: on to `next` once every drive is in `want`, else `enable_failed`
    /// (the first drive not there, its statusword) once the step has `timed_out`.
    fn enable_step(&mut self, want: DriveState, next: EnablePhase, timed_out: bool, now_ns: u64, seq: u64) {
        if self.all(want) {
            self.go(Mode::Enabling(next), now_ns, seq);
        } else if timed_out {
            let d = *self.first_not(want);
            self.raise(FaultKind::EnableFailed, d.node, u32::from(d.statusword), seq, now_ns);
        }
    }

    /// Advance enabling and shutdown by time and drive states; `send` gets the one-shot
    /// requests (NMT start, SDO) of this cycle. Returns true when the drives just became
    /// operation enabled (the caller re-anchors the targets).
    pub fn advance(&mut self, now_ns: u64, seq: u64, mut send: impl FnMut(Request)) -> bool {
        let elapsed = now_ns.saturating_sub(self.since_ns);
        let timed_out = elapsed > PHASE_TIMEOUT_NS;
        match self.mode {
            Mode::Init if self.drives[..self.n].iter().all(|d| d.alive) => {
                self.go(Mode::Enabling(EnablePhase::Nmt), now_ns, seq);
            }
            Mode::Enabling(EnablePhase::Nmt) => {
                send(Request::NmtStart);
                self.sdo_tries = 0;
                self.sdo_sent_ns = now_ns;
                self.go(Mode::Enabling(EnablePhase::Sdo), now_ns, seq);
            }
            Mode::Enabling(EnablePhase::Sdo) => {
                if self.drives[..self.n].iter().all(|d| d.csp) {
                    self.configured = true;
                    let next = if self.resetting { EnablePhase::FaultReset } else { EnablePhase::Shutdown };
                    self.go(Mode::Enabling(next), now_ns, seq);
                } else if seq == self.since_seq + 1 || now_ns.saturating_sub(self.sdo_sent_ns) > SDO_RETRY_NS {
                    if self.sdo_tries >= SDO_TRIES {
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
            Mode::Enabling(EnablePhase::FaultReset) => {
                self.enable_step(DriveState::SwitchOnDisabled, EnablePhase::Shutdown, timed_out, now_ns, seq);
            }
            Mode::Enabling(EnablePhase::Shutdown) => {
                self.enable_step(DriveState::ReadyToSwitchOn, EnablePhase::SwitchOn, timed_out, now_ns, seq);
            }
            Mode::Enabling(EnablePhase::SwitchOn) => {
                self.enable_step(DriveState::SwitchedOn, EnablePhase::Enable, timed_out, now_ns, seq);
            }
            Mode::Enabling(EnablePhase::Enable) => {
                if self.all(DriveState::OperationEnabled) {
                    self.faults.clear();
                    self.resetting = false;
                    self.go(Mode::Holding, now_ns, seq);
                    return true;
                }
                self.enable_step(DriveState::OperationEnabled, EnablePhase::Enable, timed_out, now_ns, seq);
            }
            Mode::Stopped(StopPhase::Hold { .. }) if seq >= self.since_seq + STOP_HOLD_CYCLES => {
                self.go(Mode::Stopped(StopPhase::Shutdown), now_ns, seq);
            }
            Mode::Stopped(StopPhase::Shutdown) => {
                let ok = self.drives[..self.n].iter().all(|d| {
                    matches!(
                        d.state(),
                        Some(DriveState::ReadyToSwitchOn | DriveState::SwitchOnDisabled | DriveState::Fault)
                    )
                });
                if ok || elapsed > STOP_STEP_TIMEOUT_NS {
                    self.go(Mode::Stopped(StopPhase::Disable), now_ns, seq);
                }
            }
            Mode::Stopped(StopPhase::Disable) => {
                let ok = self.drives[..self.n]
                    .iter()
                    .all(|d| matches!(d.state(), Some(DriveState::SwitchOnDisabled | DriveState::Fault)));
                if (ok && seq >= self.since_seq + STOP_DISABLE_CYCLES) || elapsed > STOP_STEP_TIMEOUT_NS {
                    self.go(Mode::Stopped(StopPhase::Done), now_ns, seq);
                }
            }
            _ => {}
        }
        false
    }

    /// The controlword of this cycle's RPDO1s, or `None` when no SYNC / RPDO1 is sent.
    pub fn controlword(&self) -> Option<u16> {
        Some(match self.mode {
            Mode::Init | Mode::Enabling(EnablePhase::Nmt | EnablePhase::Sdo) => return None,
            Mode::Enabling(EnablePhase::FaultReset) => cia402::CW_FAULT_RESET,
            Mode::Enabling(EnablePhase::Shutdown) => cia402::CW_SHUTDOWN,
            Mode::Enabling(EnablePhase::SwitchOn) => cia402::CW_SWITCH_ON,
            Mode::Enabling(EnablePhase::Enable) | Mode::Holding | Mode::Running => cia402::CW_ENABLE_OPERATION,
            Mode::Fault | Mode::Stopped(StopPhase::Hold { after_fault: true }) => cia402::CW_QUICK_STOP,
            Mode::Stopped(StopPhase::Hold { after_fault: false }) => cia402::CW_ENABLE_OPERATION,
            Mode::Stopped(StopPhase::Shutdown) => cia402::CW_SHUTDOWN,
            Mode::Stopped(StopPhase::Disable) => cia402::CW_DISABLE_VOLTAGE,
            Mode::Stopped(StopPhase::Done) => return None,
        })
    }

    /// True when the targets are to follow the drives' own positions this cycle (init,
    /// enabling, fault, and shutdown once the hold is over), rather than be stepped or frozen.
    pub fn targets_follow_drives(&self) -> bool {
        match self.mode {
            Mode::Init | Mode::Enabling(_) | Mode::Fault => true,
            Mode::Stopped(p) => !matches!(p, StopPhase::Hold { .. }),
            Mode::Holding | Mode::Running => false,
        }
    }

    /// True once shutdown has finished.
    pub fn finished(&self) -> bool {
        self.mode == Mode::Stopped(StopPhase::Done)
    }
}
