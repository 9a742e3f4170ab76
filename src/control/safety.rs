//! The safety state machine: owns the controller's state and every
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
//! or |target - actual| beyond the limit), `bus_error`, `target_overflow` (a motor target
//! that does not fit the drive's i32, e.g. under an absurd gear ratio: the targets hold, never
//! saturate), and `enable_failed` (an SDO abort or a drive that does not reach the state
//! asked for in time). A command the model cannot take is no fault: the step holds the
//! targets and telemetry reports it (`command_error`).
//!
//! Plain state, fed with decoded messages and the time: it must never read a clock, touch
//! the bus or allocate (it runs on the real-time thread).

use super::bringup::Failure;
use crate::can::BusError;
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
    /// A motor target that does not fit the drive's 32-bit range (targets held, not saturated).
    TargetOverflow,
    /// An SDO abort, or a drive that did not reach the requested state in time.
    EnableFailed,
    /// A boot-up from a drive after it was started: it reset itself.
    DriveRebooted,
    /// A heartbeat whose NMT state is not operational after start.
    NmtState,
    /// A TPDO1 whose length is not the mapping's.
    PdoLength,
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
            FaultKind::TargetOverflow => "target_overflow",
            FaultKind::EnableFailed => "enable_failed",
            FaultKind::DriveRebooted => "drive_rebooted",
            FaultKind::NmtState => "nmt_state",
            FaultKind::PdoLength => "pdo_length",
        }
    }
}

/// What more a fault knows than its code, for the message telemetry shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Detail {
    /// Nothing more.
    None,
    /// The bring-up step that refused the drive.
    BringUp(Failure),
    /// The bus error as the bus reported it.
    Bus(BusError),
}

/// One fault as telemetry reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaultRecord {
    /// What went wrong.
    pub kind: FaultKind,
    /// The drive's node id, 0 when no drive is concerned.
    pub node: u8,
    /// Detail: EMCY code, statusword, SDO abort code, following error \[counts\], or bus error word.
    pub code: u32,
    /// Cycle (telemetry `seq`) in which it was detected.
    pub seq: u64,
    /// What more is known.
    pub detail: Detail,
}

impl FaultRecord {
    /// The fault's name in telemetry (`"heartbeat_lost"`, ...).
    pub fn name(&self) -> &'static str {
        self.kind.name()
    }

    /// A bus error's kind (`"bus_off"`, `"error_passive"`, `"no_ack"`, `"protocol"`,
    /// `"tx_queue_full"`, ...); `None` for any other fault.
    pub fn bus_kind(&self) -> Option<&'static str> {
        match self.detail {
            Detail::Bus(e) => Some(e.kind()),
            _ => None,
        }
    }

    /// One line for the operator: what happened, to which drive (allocates: not for the
    /// real-time thread).
    pub fn message(&self) -> String {
        let who = if self.node == 0 { String::new() } else { format!("node {}: ", self.node) };
        let code = self.code;
        let what = match (self.kind, self.detail) {
            (_, Detail::BringUp(f)) => f.to_string(),
            (_, Detail::Bus(e)) => format!("{e} ({})", e.kind()),
            (FaultKind::HeartbeatLost, _) => "silent for 3 heartbeat periods".to_string(),
            (FaultKind::Emcy, _) => {
                format!("EMCY {code:#06X} ({})", crate::can::od::emcy_class(code as u16))
            }
            (FaultKind::DriveFault, _) => format!("statusword {code:#06X} reports a fault"),
            (FaultKind::FollowingError, _) if code == u32::from(cia402::EMCY_FOLLOWING_ERROR) => {
                "EMCY 0x8611 (following error)".to_string()
            }
            (FaultKind::FollowingError, _) if code <= 0xFFFF && code & u32::from(cia402::SW_FOLLOWING_ERROR) != 0 => {
                format!("statusword {code:#06X} reports a following error")
            }
            (FaultKind::FollowingError, _) => format!("target and position actual {code} counts apart"),
            (FaultKind::BusError, _) => format!("CAN bus error {code:#x}"),
            (FaultKind::TargetOverflow, _) => "a motor target beyond the drive's 32-bit range".to_string(),
            (FaultKind::EnableFailed, _) if code > 0xFFFF => {
                format!("SDO 0x6060 aborted: {} ({code:#010X})", crate::can::sdo::abort_name(code))
            }
            (FaultKind::EnableFailed, _) => {
                format!("did not reach the state asked for in time (statusword {code:#06X})")
            }
            (FaultKind::DriveRebooted, _) => "sent a boot-up after it was started: it has reset itself".to_string(),
            (FaultKind::NmtState, _) => {
                let state = match code {
                    0x04 => "stopped",
                    0x7F => "pre-operational",
                    _ => "unknown",
                };
                format!("heartbeat says NMT state {state} ({code:#04x}), not operational")
            }
            (FaultKind::PdoLength, _) => format!("TPDO1 of {code} bytes, the mapping has 6"),
        };
        format!("{who}{what}")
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
        let none = FaultRecord { kind: FaultKind::BusError, node: 0, code: 0, seq: 0, detail: Detail::None };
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
    /// Latest position actual \[counts\] (TPDO1).
    pub position: i32,
    /// A TPDO1 has been received.
    pub has_tpdo: bool,
    /// Cycle in which the latest TPDO1 was received.
    pub tpdo_seq: u64,
    /// A sign of life has been seen since start.
    pub alive: bool,
    /// Time of the latest sign of life \[ns\].
    pub last_life_ns: u64,
    /// The drive acknowledged mode of operation 8 (CSP).
    pub csp: bool,
    /// Its bring-up by SDO is done ([`Safety::brought_up`]).
    pub ready: bool,
    /// Its statusword at bring-up said fault, fault reaction or quick stop: enabling
    /// begins with a fault reset.
    pub needs_reset: bool,
    /// The NMT state its latest heartbeat (or boot-up) reported.
    pub nmt: Option<cia402::NmtState>,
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

/// How long one enabling step may take before `enable_failed` \[ns\], at least.
pub const PHASE_TIMEOUT_NS: u64 = 500_000_000;
/// How many control periods one enabling step may take, at least: a drive answers a
/// controlword with its statusword one or two SYNCs later \[cycles\].
pub const PHASE_CYCLES: u64 = 10;
/// How long an SDO answer may take before the request is sent again \[ns\].
pub const SDO_RETRY_NS: u64 = 100_000_000;
/// Most SDO 0x6060 = 8 requests per drive before `enable_failed` \[requests\].
pub const SDO_TRIES: u32 = 3;
/// Cycles of holding at shutdown before controlword 0x06 \[cycles\].
pub const STOP_HOLD_CYCLES: u64 = 10;
/// How long each shutdown step (0x06, then 0x00) waits for the drives before going on \[ns\].
pub const STOP_STEP_TIMEOUT_NS: u64 = PHASE_TIMEOUT_NS / 5;
/// Fewest cycles controlword 0x00 is sent at shutdown, even to drives already disabled \[cycles\].
pub const STOP_DISABLE_CYCLES: u64 = 3;
/// Silence that is a lost heartbeat, in heartbeat periods \[periods\].
pub const HEARTBEAT_PERIODS: u64 = 3;
/// Nanoseconds per millisecond [ns/ms].
const NS_PER_MS: u64 = 1_000_000;

/// One frame the machine wants sent this cycle besides SYNC and RPDO1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BringUp {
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
    /// Heartbeat period \[ms\].
    pub heartbeat_ms: u32,
    /// Following error limit \[counts\].
    pub following_error_limit: u32,
    /// No command for longer than this: running -> holding \[ns\].
    pub command_timeout_ns: u64,
    /// The control period \[ns\]: an enabling step may take [`PHASE_CYCLES`] of them when
    /// that is longer than [`PHASE_TIMEOUT_NS`].
    pub period_ns: u64,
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
    /// How long one enabling step may take \[ns\] (see [`Limits::period_ns`]).
    phase_timeout_ns: u64,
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
    /// A machine for drives `nodes` (tendon order) under `limits`, starting at time `now_ns` \[ns\].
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
            ready: false,
            needs_reset: false,
            nmt: None,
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
            phase_timeout_ns: PHASE_TIMEOUT_NS,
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
        self.phase_timeout_ns = PHASE_TIMEOUT_NS.max(PHASE_CYCLES.saturating_mul(limits.period_ns));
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
        self.raise_with(kind, node, code, Detail::None, seq, now_ns);
    }

    /// [`Safety::raise`] with what more is known of it.
    pub fn raise_with(&mut self, kind: FaultKind, node: u8, code: u32, detail: Detail, seq: u64, now_ns: u64) {
        if matches!(self.mode, Mode::Stopped(_)) {
            return;
        }
        self.faults.push(FaultRecord { kind, node, code, seq, detail });
        if self.mode != Mode::Fault {
            self.go(Mode::Fault, now_ns, seq);
        }
    }

    /// Drive `i` is brought up by SDO at `now_ns`: its statusword and position as read.
    /// Its heartbeat is watched from now on.
    pub fn brought_up(&mut self, i: usize, statusword: u16, position: i32, now_ns: u64) {
        let d = &mut self.drives[i];
        d.ready = true;
        d.alive = true;
        d.last_life_ns = now_ns;
        d.statusword = statusword;
        d.position = position;
        d.has_tpdo = true;
        d.needs_reset = matches!(
            DriveState::from_statusword(statusword),
            None | Some(DriveState::Fault | DriveState::FaultReactionActive | DriveState::QuickStopActive)
        );
    }

    /// True while the machine waits for the bring-up of the drives (init).
    pub fn bringing_up(&self) -> bool {
        self.mode == Mode::Init
    }

    /// True once the drives are started (NMT start and CSP done) and have not rebooted.
    pub fn configured(&self) -> bool {
        self.configured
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
        if let Message::Heartbeat { state, .. } = *msg {
            d.nmt = Some(state);
        }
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
            // A drive that reports any NMT state but operational after start-up no longer
            // follows targets: a boot-up is a reboot (`drive_rebooted`), any other state
            // `nmt_state`; either way it is brought up again at the reset.
            Message::Heartbeat { state, .. } if self.configured && state != cia402::NmtState::Operational => {
                self.configured = false;
                let kind =
                    if state == cia402::NmtState::BootUp { FaultKind::DriveRebooted } else { FaultKind::NmtState };
                self.raise(kind, node, state as u32, seq, now_ns);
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
    /// position that arrived this cycle against `targets` \[counts\] (a stale position of a
    /// silent drive is no evidence: its silence is reported as `heartbeat_lost`).
    pub fn check(&mut self, targets: &[i32], now_ns: u64, seq: u64) {
        if matches!(self.mode, Mode::Stopped(_)) {
            return;
        }
        for i in 0..self.n {
            let d = self.drives[i];
            // A drive under bring-up is watched by its SDO and boot-up timeouts instead.
            let watched = d.ready || self.mode != Mode::Init;
            if watched && now_ns.saturating_sub(d.last_life_ns) > self.heartbeat_timeout_ns {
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

    /// An operator command was read at `now_ns` \[ns\] (an ignored one too: the operator is there).
    pub fn command_arrived(&mut self, now_ns: u64) {
        self.last_command_ns = now_ns;
    }

    /// Holding <-> running by the operator's commands at `now_ns` \[ns\]: holding with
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
                    d.ready = false;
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
    pub fn advance(&mut self, now_ns: u64, seq: u64, mut send: impl FnMut(BringUp)) -> bool {
        let elapsed = now_ns.saturating_sub(self.since_ns);
        let timed_out = elapsed > self.phase_timeout_ns;
        match self.mode {
            Mode::Init if self.drives[..self.n].iter().all(|d| d.alive && d.ready) => {
                self.go(Mode::Enabling(EnablePhase::Nmt), now_ns, seq);
            }
            Mode::Enabling(EnablePhase::Nmt) => {
                send(BringUp::NmtStart);
                self.sdo_tries = 0;
                self.sdo_sent_ns = now_ns;
                self.go(Mode::Enabling(EnablePhase::Sdo), now_ns, seq);
            }
            Mode::Enabling(EnablePhase::Sdo) => {
                if self.drives[..self.n].iter().all(|d| d.csp) {
                    self.configured = true;
                    let reset = self.resetting || self.drives[..self.n].iter().any(|d| d.needs_reset);
                    let next = if reset { EnablePhase::FaultReset } else { EnablePhase::Shutdown };
                    self.go(Mode::Enabling(next), now_ns, seq);
                } else if seq == self.since_seq + 1 || now_ns.saturating_sub(self.sdo_sent_ns) > SDO_RETRY_NS {
                    if self.sdo_tries >= SDO_TRIES {
                        let d = *self.drives[..self.n].iter().find(|d| !d.csp).unwrap_or(&self.drives[0]);
                        self.raise(FaultKind::EnableFailed, d.node, 0, seq, now_ns);
                    } else {
                        if self.sdo_tries > 0 {
                            send(BringUp::NmtStart);
                        }
                        send(BringUp::SdoCsp);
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

#[cfg(test)]
mod tests {
    //! Every transition of the module's diagram as a table row: (start, event) -> (mode,
    //! controlword, frames requested, faults added, run change), all asserted on every row.
    //! A start is reached through the machine's own transitions, never by setting fields.

    use super::*;
    use crate::can::cia402::NmtState;
    use BringUp::{NmtStart, SdoCsp};
    use EnablePhase as E;
    use Mode::{Enabling, Fault as Faulted, Holding, Init, Running, Stopped};

    const NODES: [u8; 2] = [1, 2];
    /// Heartbeat period [ms].
    const HEARTBEAT_MS: u32 = 100;
    /// 3 heartbeat periods written out [ns].
    const HB_LOST_NS: u64 = 300_000_000;
    /// Following error limit [counts].
    const FE_LIMIT: u32 = 1000;
    /// Command timeout [ns].
    const CMD_TIMEOUT_NS: u64 = 50_000_000;
    /// One control cycle [ns].
    const CYCLE_NS: u64 = 1_000_000;

    const SW_DISABLED: u16 = 0x0040;
    const SW_READY: u16 = 0x0021;
    const SW_ON: u16 = 0x0023;
    const SW_ENABLED: u16 = 0x0027;
    const SW_QUICK_STOP: u16 = 0x0007;
    const SW_FAULT: u16 = 0x0008;
    /// Operation enabled with the following error bit 13.
    const SW_FE: u16 = 0x2027;
    /// SDO abort 0x06090030: value range exceeded.
    const ABORT_RANGE: u32 = 0x0609_0030;

    const HOLD: StopPhase = StopPhase::Hold { after_fault: false };
    const HOLD_QS: StopPhase = StopPhase::Hold { after_fault: true };

    /// One cycle's input.
    #[derive(Clone, Copy, Debug)]
    enum Ev {
        /// One cycle, an operational heartbeat from every drive.
        Tick,
        /// One cycle, a heartbeat from this node only.
        LifeOf(u8),
        /// A cycle this long [ns] after the previous one, a heartbeat from this node only.
        LifeOfAfter(u64, u8),
        /// One cycle, TPDO1 (statusword, position [counts]) from every drive.
        Tpdo(u16, i32),
        /// A cycle this long [ns] after the previous one, TPDO1 (statusword, position 0) from every drive.
        TpdoAfter(u64, u16),
        /// A cycle this long [ns] after the previous one, a heartbeat from every drive.
        Wait(u64),
        /// A cycle this long [ns] after the previous one, nothing received.
        Silence(u64),
        /// One cycle, every drive answers the previous controlword (TPDO1 at position 0).
        Follow,
        /// One cycle, an EMCY with this code from node 1.
        Emergency(u16),
        /// One cycle, a heartbeat in this NMT state from node 1.
        Heartbeat(NmtState),
        /// One cycle, SDO 0x6060 acknowledged by this node.
        SdoAck(u8),
        /// One cycle, SDO 0x6060 acknowledged by every drive.
        SdoAckAll,
        /// One cycle, SDO 0x6060 aborted by node 1 with this code.
        SdoAbort(u32),
        /// One cycle, a fault raised by the loop itself (node 0), as the loop body (`control::core`) raises bus and solve errors.
        Raise(FaultKind, u32),
        /// One cycle, an operator command read and not ignored.
        Command,
        /// One cycle, an operator command read but ignored (after a stop).
        IgnoredCommand,
        /// A cycle this long [ns] after the previous one, with a command and heartbeats.
        CommandAfter(u64),
        /// One cycle, operator stop.
        Stop,
        /// One cycle, operator reset.
        Reset,
        /// One cycle, shutdown.
        Shutdown,
    }

    /// What one cycle produced besides the new mode.
    #[derive(Debug, PartialEq)]
    struct Out {
        sent: Vec<BringUp>,
        faults: Vec<(FaultKind, u8, u32)>,
        run: RunChange,
        enabled: bool,
    }

    /// The machine with the loop's call order (`ControlCore::cycle`): frames, checks, shutdown,
    /// reset, commands and stop, advance, then holding <-> running.
    struct Bench {
        s: Safety,
        now: u64,
        seq: u64,
        /// A command is waiting that no stop has made ignored.
        new_command: bool,
        /// This cycle's controlword.
        cw: Option<u16>,
        /// The drives' statusword (`Follow`).
        sw: u16,
    }

    fn limits() -> Limits {
        Limits {
            heartbeat_ms: HEARTBEAT_MS,
            following_error_limit: FE_LIMIT,
            command_timeout_ns: CMD_TIMEOUT_NS,
            period_ns: 1_000_000,
        }
    }

    /// A simple drive's answer to a controlword.
    fn answer(cw: Option<u16>, sw: u16) -> u16 {
        match cw {
            Some(cia402::CW_FAULT_RESET | cia402::CW_DISABLE_VOLTAGE) => SW_DISABLED,
            Some(cia402::CW_SHUTDOWN) => SW_READY,
            Some(cia402::CW_SWITCH_ON) => SW_ON,
            Some(cia402::CW_ENABLE_OPERATION) => SW_ENABLED,
            Some(cia402::CW_QUICK_STOP) => SW_QUICK_STOP,
            _ => sw,
        }
    }

    impl Bench {
        fn new() -> Bench {
            Bench { s: Safety::new(&NODES, limits(), 0), now: 0, seq: 0, new_command: false, cw: None, sw: SW_DISABLED }
        }

        fn feed(&mut self, m: Message) {
            self.s.on_message(&m, self.now, self.seq);
        }

        fn tpdo_all(&mut self, statusword: u16, position: i32) {
            for node in NODES {
                self.feed(Message::Tpdo1 { node, statusword, position });
            }
        }

        fn heartbeat_all(&mut self) {
            for node in NODES {
                self.feed(Message::Heartbeat { node, state: NmtState::Operational });
            }
        }

        fn cycle(&mut self, ev: Ev) -> Out {
            use Ev::*;
            self.now += match ev {
                TpdoAfter(ns, _) | LifeOfAfter(ns, _) | Wait(ns) | Silence(ns) | CommandAfter(ns) => ns,
                _ => CYCLE_NS,
            };
            self.seq += 1;
            let (now, seq) = (self.now, self.seq);
            // The bring-up by SDO (`control::bringup`, run by the loop body) done at once.
            for d in &mut self.s.drives {
                d.ready = true;
            }
            let before = self.s.faults().as_slice().len();
            match ev {
                Tick | Wait(_) | CommandAfter(_) => self.heartbeat_all(),
                LifeOf(node) | LifeOfAfter(_, node) => {
                    self.feed(Message::Heartbeat { node, state: NmtState::Operational })
                }
                Tpdo(sw, pos) => self.tpdo_all(sw, pos),
                TpdoAfter(_, sw) => self.tpdo_all(sw, 0),
                Follow => {
                    self.sw = answer(self.cw, self.sw);
                    self.tpdo_all(self.sw, 0);
                }
                Emergency(code) => {
                    self.feed(Message::Emcy { node: 1, emcy: cia402::Emcy { code, register: 1, manufacturer: [0; 5] } })
                }
                Heartbeat(state) => self.feed(Message::Heartbeat { node: 1, state }),
                SdoAck(node) => self.feed(sdo_ack(node)),
                SdoAckAll => {
                    for node in NODES {
                        self.feed(sdo_ack(node));
                    }
                }
                SdoAbort(code) => self.feed(Message::SdoResponse {
                    node: 1,
                    response: SdoResponse::Abort { index: cia402::OD_MODES_OF_OPERATION, sub: 0, code },
                }),
                Raise(kind, code) => self.s.raise(kind, 0, code, seq, now),
                _ => {}
            }
            self.s.check(&[0; 2], now, seq);
            let mut run = RunChange::Unchanged;
            match ev {
                Shutdown => self.s.shutdown(now, seq),
                Reset => self.s.reset(now, seq),
                Command | CommandAfter(_) => {
                    self.s.command_arrived(now);
                    self.new_command = true;
                }
                IgnoredCommand => self.s.command_arrived(now),
                Stop => {
                    self.new_command = false;
                    run = self.s.stop(now, seq);
                }
                _ => {}
            }
            let mut sent = Vec::new();
            let enabled = self.s.advance(now, seq, |r| sent.push(r));
            let follow = self.s.follow_commands(self.new_command, now, seq);
            if follow != RunChange::Unchanged {
                assert_eq!(run, RunChange::Unchanged, "two run changes in one cycle");
                run = follow;
            }
            self.cw = self.s.controlword();
            // (A successful enable clears the list: nothing was added then.)
            let faults = self
                .s
                .faults()
                .as_slice()
                .get(before..)
                .unwrap_or_default()
                .iter()
                .map(|f| {
                    assert_eq!(f.seq, seq, "a fault is recorded with its cycle");
                    (f.kind, f.node, f.code)
                })
                .collect();
            Out { sent, faults, run, enabled }
        }

        fn run(&mut self, evs: &[Ev]) {
            for &e in evs {
                self.cycle(e);
            }
        }
    }

    fn sdo_ack(node: u8) -> Message {
        Message::SdoResponse {
            node,
            response: SdoResponse::DownloadAck { index: cia402::OD_MODES_OF_OPERATION, sub: 0 },
        }
    }

    /// Where a row starts.
    #[derive(Clone, Copy, Debug)]
    enum Start {
        /// The mode itself, reached the shortest way.
        At(Mode),
        /// Waiting for SDO answers after this many requests.
        SdoTried(u32),
        /// Holding after a command timeout, the stale command not ignored.
        TimedOut,
        /// In fault after a drive rebooted (the drives must be configured again).
        FaultUnconfigured,
    }

    fn reach(start: Start) -> Bench {
        use Ev::*;
        let mut b = Bench::new();
        let want = match start {
            Start::At(m) => m,
            Start::SdoTried(_) => Enabling(E::Sdo),
            Start::TimedOut => Holding,
            Start::FaultUnconfigured => Faulted,
        };
        let to_sdo = [Tick, Tick];
        let to_shutdown = [Tick, Tick, Tick, SdoAckAll];
        let to_holding = [Tick, Tick, Tick, SdoAckAll, Tpdo(SW_READY, 0), Tpdo(SW_ON, 0), Tpdo(SW_ENABLED, 0)];
        match start {
            Start::At(Init) => {}
            Start::At(Enabling(E::Nmt)) => b.run(&[Tick]),
            Start::At(Enabling(E::Sdo)) => b.run(&to_sdo),
            Start::SdoTried(n) => {
                b.run(&[Tick, Tick, Tick]);
                for _ in 1..n {
                    b.run(&[Wait(SDO_RETRY_NS + 1)]);
                }
                assert_eq!(b.s.sdo_tries, n);
            }
            Start::At(Enabling(E::Shutdown)) => b.run(&to_shutdown),
            Start::At(Enabling(E::SwitchOn)) => b.run(&to_holding[..5]),
            Start::At(Enabling(E::Enable)) => b.run(&to_holding[..6]),
            Start::At(Holding) => b.run(&to_holding),
            Start::At(Running) => b.run(&[&to_holding[..], &[Command]].concat()),
            Start::TimedOut => b.run(&[&to_holding[..], &[Command, Wait(CMD_TIMEOUT_NS + 1)]].concat()),
            Start::At(Faulted) => b.run(&[&to_holding[..], &[Raise(FaultKind::BusError, 7)]].concat()),
            Start::FaultUnconfigured => b.run(&[&to_holding[..], &[Heartbeat(NmtState::PreOperational)]].concat()),
            Start::At(Enabling(E::FaultReset)) => {
                b.run(&[&to_holding[..], &[Raise(FaultKind::BusError, 7), Reset]].concat())
            }
            Start::At(Stopped(StopPhase::Hold { after_fault })) => {
                b = reach(Start::At(if after_fault { Faulted } else { Holding }));
                b.run(&[Shutdown]);
            }
            Start::At(Stopped(StopPhase::Shutdown)) => {
                b = reach(Start::At(Stopped(HOLD)));
                b.run(&[Follow; STOP_HOLD_CYCLES as usize]);
            }
            Start::At(Stopped(StopPhase::Disable)) => {
                b = reach(Start::At(Stopped(StopPhase::Shutdown)));
                b.run(&[Follow]);
            }
            Start::At(Stopped(StopPhase::Done)) => b.run(&[Shutdown]),
        }
        assert_eq!(b.s.mode(), want, "reaching {start:?}");
        b
    }

    struct Row {
        from: Start,
        ev: Ev,
        mode: Mode,
        cw: Option<u16>,
        out: Out,
    }

    fn row(from: Start, ev: Ev, mode: Mode, cw: Option<u16>) -> Row {
        Row { from, ev, mode, cw, out: Out { sent: vec![], faults: vec![], run: RunChange::Unchanged, enabled: false } }
    }

    impl Row {
        fn sent(mut self, r: &[BringUp]) -> Row {
            self.out.sent = r.to_vec();
            self
        }
        fn faults(mut self, f: &[(FaultKind, u8, u32)]) -> Row {
            self.out.faults = f.to_vec();
            self
        }
        fn run(mut self, r: RunChange) -> Row {
            self.out.run = r;
            self
        }
        fn enabled(mut self) -> Row {
            self.out.enabled = true;
            self
        }
    }

    fn check_rows(rows: Vec<Row>) {
        for r in rows {
            let mut b = reach(r.from);
            let out = b.cycle(r.ev);
            let what = format!("{:?} + {:?}", r.from, r.ev);
            assert_eq!(b.s.mode(), r.mode, "{what}: mode");
            assert_eq!(b.s.state(), r.mode.state(), "{what}: state");
            assert_eq!(b.s.controlword(), r.cw, "{what}: controlword");
            assert_eq!(out, r.out, "{what}: requests, faults, run change, enabled");
        }
    }

    const CW_80: Option<u16> = Some(cia402::CW_FAULT_RESET);
    const CW_06: Option<u16> = Some(cia402::CW_SHUTDOWN);
    const CW_07: Option<u16> = Some(cia402::CW_SWITCH_ON);
    const CW_0F: Option<u16> = Some(cia402::CW_ENABLE_OPERATION);
    const CW_02: Option<u16> = Some(cia402::CW_QUICK_STOP);
    const CW_00: Option<u16> = Some(cia402::CW_DISABLE_VOLTAGE);

    #[test]
    fn controlwords_are_the_cia402_values() {
        assert_eq!([CW_80, CW_06, CW_07, CW_0F, CW_02, CW_00], [0x80, 0x06, 0x07, 0x0F, 0x02, 0x00].map(Some));
    }

    #[test]
    fn the_named_timeouts_and_counts() {
        assert_eq!(PHASE_TIMEOUT_NS, 500_000_000);
        assert_eq!(SDO_RETRY_NS, 100_000_000);
        assert_eq!(SDO_TRIES, 3);
        assert_eq!(STOP_HOLD_CYCLES, 10);
        assert_eq!(STOP_STEP_TIMEOUT_NS, 100_000_000);
        assert_eq!(STOP_DISABLE_CYCLES, 3);
        assert_eq!(HEARTBEAT_PERIODS, 3);
    }

    #[test]
    fn every_mode_has_its_telemetry_state() {
        let table = [
            (Init, "init"),
            (Enabling(E::Nmt), "enabling"),
            (Enabling(E::Sdo), "enabling"),
            (Enabling(E::FaultReset), "enabling"),
            (Enabling(E::Shutdown), "enabling"),
            (Enabling(E::SwitchOn), "enabling"),
            (Enabling(E::Enable), "enabling"),
            (Holding, "holding"),
            (Running, "running"),
            (Faulted, "fault"),
            (Stopped(HOLD), "stopped"),
            (Stopped(HOLD_QS), "stopped"),
            (Stopped(StopPhase::Shutdown), "stopped"),
            (Stopped(StopPhase::Disable), "stopped"),
            (Stopped(StopPhase::Done), "stopped"),
        ];
        for (m, name) in table {
            assert_eq!(m.state().name(), name, "{m:?}");
        }
        assert_eq!(Safety::new(&NODES, limits(), 0).mode(), Init);
    }

    #[test]
    fn start_up_steps_and_their_timeouts() {
        use Ev::*;
        use FaultKind::EnableFailed;
        let at = Start::At;
        check_rows(vec![
            // init -> enabling on a sign of life from every drive (a fault bit is not watched yet).
            row(at(Init), LifeOf(1), Init, None),
            row(at(Init), LifeOf(2), Init, None),
            row(at(Init), Tick, Enabling(E::Nmt), None),
            row(at(Init), Tpdo(SW_FAULT, 0), Enabling(E::Nmt), None),
            // NMT start, then SDO 0x6060 = 8 in the next cycle, retried with NMT start.
            row(at(Enabling(E::Nmt)), Tick, Enabling(E::Sdo), None).sent(&[NmtStart]),
            row(at(Enabling(E::Sdo)), Tick, Enabling(E::Sdo), None).sent(&[SdoCsp]),
            row(Start::SdoTried(1), Wait(SDO_RETRY_NS), Enabling(E::Sdo), None),
            row(Start::SdoTried(1), Wait(SDO_RETRY_NS + 1), Enabling(E::Sdo), None).sent(&[NmtStart, SdoCsp]),
            row(Start::SdoTried(2), Wait(SDO_RETRY_NS + 1), Enabling(E::Sdo), None).sent(&[NmtStart, SdoCsp]),
            row(Start::SdoTried(SDO_TRIES), Wait(SDO_RETRY_NS), Enabling(E::Sdo), None),
            row(Start::SdoTried(SDO_TRIES), Wait(SDO_RETRY_NS + 1), Faulted, CW_02).faults(&[(EnableFailed, 1, 0)]),
            row(Start::SdoTried(1), SdoAck(1), Enabling(E::Sdo), None),
            row(Start::SdoTried(1), SdoAckAll, Enabling(E::Shutdown), CW_06),
            row(Start::SdoTried(1), SdoAbort(ABORT_RANGE), Faulted, CW_02).faults(&[(EnableFailed, 1, ABORT_RANGE)]),
            // 0x06 -> 0x07 -> 0x0F, each step done when every drive reports the state asked for.
            row(at(Enabling(E::Shutdown)), Tpdo(SW_READY, 0), Enabling(E::SwitchOn), CW_07),
            row(at(Enabling(E::SwitchOn)), Tpdo(SW_ON, 0), Enabling(E::Enable), CW_0F),
            row(at(Enabling(E::Enable)), Tpdo(SW_ENABLED, 0), Holding, CW_0F).enabled(),
            row(at(Enabling(E::FaultReset)), Tpdo(SW_DISABLED, 0), Enabling(E::Shutdown), CW_06),
            // A step that takes longer than PHASE_TIMEOUT_NS: enable_failed, first drive, its statusword.
            row(at(Enabling(E::FaultReset)), TpdoAfter(PHASE_TIMEOUT_NS, SW_FAULT), Enabling(E::FaultReset), CW_80),
            row(at(Enabling(E::FaultReset)), TpdoAfter(PHASE_TIMEOUT_NS + 1, SW_FAULT), Faulted, CW_02).faults(&[(
                EnableFailed,
                1,
                u32::from(SW_FAULT),
            )]),
            row(at(Enabling(E::Shutdown)), TpdoAfter(PHASE_TIMEOUT_NS, SW_DISABLED), Enabling(E::Shutdown), CW_06),
            row(at(Enabling(E::Shutdown)), TpdoAfter(PHASE_TIMEOUT_NS + 1, SW_DISABLED), Faulted, CW_02).faults(&[(
                EnableFailed,
                1,
                u32::from(SW_DISABLED),
            )]),
            row(at(Enabling(E::SwitchOn)), TpdoAfter(PHASE_TIMEOUT_NS, SW_READY), Enabling(E::SwitchOn), CW_07),
            row(at(Enabling(E::SwitchOn)), TpdoAfter(PHASE_TIMEOUT_NS + 1, SW_READY), Faulted, CW_02).faults(&[(
                EnableFailed,
                1,
                u32::from(SW_READY),
            )]),
            row(at(Enabling(E::Enable)), TpdoAfter(PHASE_TIMEOUT_NS, SW_ON), Enabling(E::Enable), CW_0F),
            row(at(Enabling(E::Enable)), TpdoAfter(PHASE_TIMEOUT_NS + 1, SW_ON), Faulted, CW_02).faults(&[(
                EnableFailed,
                1,
                u32::from(SW_ON),
            )]),
        ]);
        // At 10 Hz a step may take 10 periods, 1 s: a drive answering at a SYNC has the time.
        let slow = Limits { period_ns: 100_000_000, ..limits() };
        let mut b = reach(Start::At(Enabling(E::Shutdown)));
        b.s.set_limits(slow);
        b.cycle(Ev::TpdoAfter(PHASE_CYCLES * slow.period_ns, SW_DISABLED));
        assert_eq!(b.s.mode(), Mode::Enabling(E::Shutdown), "10 periods: still waiting");
        let mut b = reach(Start::At(Enabling(E::Shutdown)));
        b.s.set_limits(slow);
        let r = b.cycle(Ev::TpdoAfter(PHASE_CYCLES * slow.period_ns + 1, SW_DISABLED));
        assert_eq!(b.s.mode(), Mode::Fault, "past 10 periods");
        assert_eq!(r.faults, [(EnableFailed, 1, u32::from(SW_DISABLED))]);
    }

    #[test]
    fn holding_and_running() {
        use Ev::*;
        use RunChange::{Held, Started};
        let at = Start::At;
        check_rows(vec![
            row(at(Holding), Command, Running, CW_0F).run(Started),
            row(at(Holding), IgnoredCommand, Holding, CW_0F),
            row(at(Holding), Tick, Holding, CW_0F),
            row(at(Holding), Stop, Holding, CW_0F),
            row(at(Running), Stop, Holding, CW_0F).run(Held),
            row(at(Running), Tick, Running, CW_0F),
            row(at(Running), Wait(CMD_TIMEOUT_NS), Running, CW_0F),
            row(at(Running), Wait(CMD_TIMEOUT_NS + 1), Holding, CW_0F).run(Held),
            row(at(Running), CommandAfter(CMD_TIMEOUT_NS + 1), Running, CW_0F),
            // A command older than the timeout does not start running; a fresh one does.
            row(Start::TimedOut, Tick, Holding, CW_0F),
            row(Start::TimedOut, Command, Running, CW_0F).run(Started),
            // Commands move nothing outside holding.
            row(at(Init), Command, Init, None),
            row(at(Enabling(E::Shutdown)), Command, Enabling(E::Shutdown), CW_06),
            row(at(Faulted), Command, Faulted, CW_02),
            row(at(Stopped(HOLD)), Command, Stopped(HOLD), CW_0F),
            row(at(Faulted), Stop, Faulted, CW_02),
        ]);
    }

    /// Every fault kind, from `from`, with the faults it records.
    fn fault_rows(from: Start) -> Vec<Row> {
        use Ev::*;
        use FaultKind::*;
        let pre_op = cia402::NmtState::PreOperational as u32;
        let fe_bit = u32::from(SW_FE);
        let fe_limit = i32::try_from(FE_LIMIT).unwrap();
        let enabled = matches!(from, Start::At(Holding | Running));
        let mut rows = vec![
            row(from, Silence(HB_LOST_NS + 1), Faulted, CW_02).faults(&[(HeartbeatLost, 1, 0), (HeartbeatLost, 2, 0)]),
            row(from, Emergency(0x2310), Faulted, CW_02).faults(&[(Emcy, 1, 0x2310)]),
            row(from, Emergency(cia402::EMCY_FOLLOWING_ERROR), Faulted, CW_02).faults(&[(FollowingError, 1, 0x8611)]),
            row(from, Tpdo(SW_FAULT, 0), Faulted, CW_02).faults(&[(DriveFault, 1, 0x0008), (DriveFault, 2, 0x0008)]),
            row(from, Heartbeat(cia402::NmtState::PreOperational), Faulted, CW_02).faults(&[(NmtState, 1, pre_op)]),
            row(from, Heartbeat(cia402::NmtState::BootUp), Faulted, CW_02).faults(&[(DriveRebooted, 1, 0)]),
            row(from, Tpdo(SW_FE, 0), Faulted, CW_02)
                .faults(&[(FollowingError, 1, fe_bit), (FollowingError, 2, fe_bit)]),
            row(from, Raise(BusError, 0x12), Faulted, CW_02).faults(&[(BusError, 0, 0x12)]),
            row(from, Raise(TargetOverflow, 0), Faulted, CW_02).faults(&[(TargetOverflow, 0, 0)]),
            row(from, SdoAbort(ABORT_RANGE), Faulted, CW_02).faults(&[(EnableFailed, 1, ABORT_RANGE)]),
            // The EMCY "no error" is no fault.
            row(from, Emergency(cia402::EMCY_NO_ERROR), reach(from).s.mode(), reach(from).s.controlword()),
        ];
        if enabled {
            // |target - actual| beyond the limit [counts], either side; at the limit is no fault.
            let mode = reach(from).s.mode();
            rows.push(row(from, Tpdo(SW_ENABLED, fe_limit), mode, CW_0F));
            rows.push(row(from, Tpdo(SW_ENABLED, -fe_limit), mode, CW_0F));
            // Positions are compared only while enabled: the first drive's error ends that.
            rows.push(row(from, Tpdo(SW_ENABLED, fe_limit + 1), Faulted, CW_02).faults(&[(
                FollowingError,
                1,
                FE_LIMIT + 1,
            )]));
            rows.push(row(from, Tpdo(SW_ENABLED, -fe_limit - 1), Faulted, CW_02).faults(&[(
                FollowingError,
                1,
                FE_LIMIT + 1,
            )]));
        } else {
            // Positions are not compared while enabling.
            rows.push(row(from, Tpdo(SW_ENABLED, fe_limit + 1), Enabling(E::Shutdown), CW_06));
        }
        rows
    }

    #[test]
    fn every_fault_kind_from_holding() {
        check_rows(fault_rows(Start::At(Holding)));
    }

    #[test]
    fn every_fault_kind_from_running() {
        check_rows(fault_rows(Start::At(Running)));
    }

    #[test]
    fn every_fault_kind_from_enabling() {
        check_rows(fault_rows(Start::At(Enabling(E::Shutdown))));
    }

    #[test]
    fn faults_elsewhere() {
        use Ev::*;
        use FaultKind::*;
        let at = Start::At;
        check_rows(vec![
            // In init only what is not a statusword counts (the drives are not started yet).
            row(at(Init), Emergency(0x2310), Faulted, CW_02).faults(&[(Emcy, 1, 0x2310)]),
            // In fault a new kind or node is added, a repeat is not.
            row(at(Faulted), Emergency(0x2310), Faulted, CW_02).faults(&[(Emcy, 1, 0x2310)]),
            row(at(Faulted), Raise(BusError, 9), Faulted, CW_02),
            // During a fault reset a drive still in fault is expected.
            row(at(Enabling(E::FaultReset)), Tpdo(SW_FAULT, 0), Enabling(E::FaultReset), CW_80),
            // Once stopped nothing is a fault.
            row(at(Stopped(HOLD)), Emergency(0x2310), Stopped(HOLD), CW_0F),
            row(at(Stopped(HOLD)), Tpdo(SW_FAULT, 0), Stopped(HOLD), CW_0F),
            row(at(Stopped(StopPhase::Done)), Silence(HB_LOST_NS + 1), Stopped(StopPhase::Done), None),
            row(at(Stopped(HOLD)), Raise(BusError, 9), Stopped(HOLD), CW_0F),
        ]);
    }

    #[test]
    fn heartbeat_lost_after_exactly_three_periods() {
        use Ev::*;
        use FaultKind::HeartbeatLost;
        assert_eq!(HEARTBEAT_PERIODS * u64::from(HEARTBEAT_MS) * 1_000_000, HB_LOST_NS);
        let both = [(HeartbeatLost, 1, 0), (HeartbeatLost, 2, 0)];
        let at = Start::At;
        check_rows(vec![
            row(at(Init), Silence(HB_LOST_NS), Init, None),
            row(at(Init), Silence(HB_LOST_NS + 1), Faulted, CW_02).faults(&both),
            row(at(Holding), Silence(HB_LOST_NS), Holding, CW_0F),
            row(at(Holding), Silence(HB_LOST_NS + 1), Faulted, CW_02).faults(&both),
            row(at(Enabling(E::Sdo)), Silence(HB_LOST_NS), Enabling(E::Sdo), None).sent(&[SdoCsp]),
            row(at(Enabling(E::Sdo)), Silence(HB_LOST_NS + 1), Faulted, CW_02).faults(&both),
            // One silent drive: only it is named.
            row(at(Holding), LifeOfAfter(HB_LOST_NS + 1, 2), Faulted, CW_02).faults(&[(HeartbeatLost, 1, 0)]),
            row(at(Running), LifeOfAfter(HB_LOST_NS + 1, 1), Faulted, CW_02).faults(&[(HeartbeatLost, 2, 0)]),
        ]);
        // A configuration swap changes the period: 3 x 50 ms.
        let mut b = reach(Start::At(Holding));
        b.s.set_limits(Limits { heartbeat_ms: 50, ..limits() });
        assert_eq!(b.cycle(Ev::Silence(150_000_000)).faults, []);
        let mut b = reach(Start::At(Holding));
        b.s.set_limits(Limits { heartbeat_ms: 50, ..limits() });
        assert_eq!(b.cycle(Ev::Silence(150_000_001)).faults, both);
    }

    #[test]
    fn reset_only_from_fault() {
        use Ev::*;
        let at = Start::At;
        check_rows(vec![
            row(at(Faulted), Reset, Enabling(E::FaultReset), CW_80),
            // Back to init: the drives are brought up by SDO again (done at the next cycle here).
            row(Start::FaultUnconfigured, Reset, Init, None),
            row(at(Init), Reset, Init, None),
            row(at(Enabling(E::Sdo)), Reset, Enabling(E::Sdo), None).sent(&[SdoCsp]),
            row(at(Enabling(E::Shutdown)), Reset, Enabling(E::Shutdown), CW_06),
            row(at(Holding), Reset, Holding, CW_0F),
            row(at(Running), Reset, Running, CW_0F),
            row(at(Stopped(HOLD_QS)), Reset, Stopped(HOLD_QS), CW_02),
            row(at(Stopped(StopPhase::Done)), Reset, Stopped(StopPhase::Done), None),
        ]);
    }

    /// (event, mode, controlword, requests) cycle after cycle from `from`.
    fn check_steps(from: Start, steps: &[(Ev, Mode, Option<u16>, &[BringUp])]) {
        let mut b = reach(from);
        for (k, &(ev, mode, cw, sent)) in steps.iter().enumerate() {
            let out = b.cycle(ev);
            let what = format!("{from:?}, step {k} ({ev:?})");
            assert_eq!((b.s.mode(), b.s.controlword()), (mode, cw), "{what}");
            assert_eq!(out.sent, sent, "{what}");
            assert_eq!(out.faults, [], "{what}");
            assert_eq!(out.enabled, mode == Holding, "{what}");
        }
    }

    #[test]
    fn reset_from_fault_enables_again_to_holding() {
        use Ev::*;
        let mut b = reach(Start::At(Faulted));
        assert_eq!(b.s.faults().as_slice().len(), 1);
        check_steps(
            Start::At(Faulted),
            &[
                (Reset, Enabling(E::FaultReset), CW_80, &[]),
                (Follow, Enabling(E::Shutdown), CW_06, &[]),
                (Follow, Enabling(E::SwitchOn), CW_07, &[]),
                (Follow, Enabling(E::Enable), CW_0F, &[]),
                (Follow, Holding, CW_0F, &[]),
            ],
        );
        // The faults are forgotten once enabled again.
        b.run(&[Reset, Follow, Follow, Follow, Follow]);
        assert_eq!(b.s.mode(), Holding);
        assert!(b.s.faults().is_empty());
    }

    #[test]
    fn reset_after_a_reboot_configures_the_drives_again() {
        use Ev::*;
        let mut b = reach(Start::FaultUnconfigured);
        assert!(b.s.drives().iter().all(|d| d.csp));
        b.s.reset(b.now, b.seq);
        assert_eq!(b.s.mode(), Init);
        assert!(b.s.drives().iter().all(|d| !d.csp), "CSP mode is asked for again");
        assert!(b.s.drives().iter().all(|d| !d.ready), "the drives are brought up again");
        check_steps(
            Start::FaultUnconfigured,
            &[
                // Init until the bring-up by SDO is done (at the next cycle here).
                (Reset, Init, None, &[]),
                (Tick, Enabling(E::Nmt), None, &[]),
                (Tick, Enabling(E::Sdo), None, &[NmtStart]),
                (Tick, Enabling(E::Sdo), None, &[SdoCsp]),
                // After a reset the drives pass through fault reset.
                (SdoAckAll, Enabling(E::FaultReset), CW_80, &[]),
                (Follow, Enabling(E::Shutdown), CW_06, &[]),
                (Follow, Enabling(E::SwitchOn), CW_07, &[]),
                (Follow, Enabling(E::Enable), CW_0F, &[]),
                (Follow, Holding, CW_0F, &[]),
            ],
        );
    }

    #[test]
    fn shutdown_from_each_state() {
        use Ev::*;
        let at = Start::At;
        let done = Stopped(StopPhase::Done);
        check_rows(vec![
            // Nothing was sent yet: done at once.
            row(at(Init), Shutdown, done, None),
            row(at(Enabling(E::Nmt)), Shutdown, done, None),
            row(at(Enabling(E::Sdo)), Shutdown, done, None),
            // Else hold first: enable operation, or quick stop after a fault.
            row(at(Enabling(E::FaultReset)), Shutdown, Stopped(HOLD), CW_0F),
            row(at(Enabling(E::Shutdown)), Shutdown, Stopped(HOLD), CW_0F),
            row(at(Enabling(E::SwitchOn)), Shutdown, Stopped(HOLD), CW_0F),
            row(at(Enabling(E::Enable)), Shutdown, Stopped(HOLD), CW_0F),
            row(at(Holding), Shutdown, Stopped(HOLD), CW_0F),
            row(at(Running), Shutdown, Stopped(HOLD), CW_0F),
            row(at(Faulted), Shutdown, Stopped(HOLD_QS), CW_02),
            // Once stopped, shutdown again changes nothing.
            row(at(Stopped(HOLD)), Shutdown, Stopped(HOLD), CW_0F),
            row(at(Stopped(StopPhase::Disable)), Shutdown, Stopped(StopPhase::Disable), CW_00),
            row(at(done), Shutdown, done, None),
            // Each step of shutdown, and its timeout when the drives do not answer.
            row(at(Stopped(StopPhase::Shutdown)), Tpdo(SW_READY, 0), Stopped(StopPhase::Disable), CW_00),
            row(at(Stopped(StopPhase::Shutdown)), Tpdo(SW_FAULT, 0), Stopped(StopPhase::Disable), CW_00),
            row(
                at(Stopped(StopPhase::Shutdown)),
                TpdoAfter(STOP_STEP_TIMEOUT_NS, SW_ENABLED),
                Stopped(StopPhase::Shutdown),
                CW_06,
            ),
            row(
                at(Stopped(StopPhase::Shutdown)),
                TpdoAfter(STOP_STEP_TIMEOUT_NS + 1, SW_ENABLED),
                Stopped(StopPhase::Disable),
                CW_00,
            ),
            row(at(Stopped(StopPhase::Disable)), Tpdo(SW_DISABLED, 0), Stopped(StopPhase::Disable), CW_00),
            row(
                at(Stopped(StopPhase::Disable)),
                TpdoAfter(STOP_STEP_TIMEOUT_NS, SW_READY),
                Stopped(StopPhase::Disable),
                CW_00,
            ),
            row(at(Stopped(StopPhase::Disable)), TpdoAfter(STOP_STEP_TIMEOUT_NS + 1, SW_READY), done, None),
        ]);
        assert_eq!(STOP_STEP_TIMEOUT_NS, 100_000_000);
    }

    #[test]
    fn shutdown_holds_then_sends_06_then_00() {
        // The controlwords of every cycle from the shutdown request to the end, the drives
        // answering each one: STOP_HOLD_CYCLES of hold, 0x06 until ready to switch on, then
        // STOP_DISABLE_CYCLES of 0x00.
        let hold = |cw: u16| [Some(cw); STOP_HOLD_CYCLES as usize];
        let tail = [CW_06, CW_00, CW_00, CW_00];
        assert_eq!(STOP_DISABLE_CYCLES, 3);
        let table: [(Mode, Vec<Option<u16>>); 9] = [
            (Init, vec![]),
            (Enabling(E::Nmt), vec![]),
            (Enabling(E::Sdo), vec![]),
            (Enabling(E::FaultReset), [&hold(0x0F)[..], &tail].concat()),
            (Enabling(E::SwitchOn), [&hold(0x0F)[..], &tail].concat()),
            (Enabling(E::Enable), [&hold(0x0F)[..], &tail].concat()),
            (Holding, [&hold(0x0F)[..], &tail].concat()),
            (Running, [&hold(0x0F)[..], &tail].concat()),
            (Faulted, [&hold(0x02)[..], &tail].concat()),
        ];
        for (from, want) in table {
            let mut b = reach(Start::At(from));
            let mut cws = vec![];
            b.cycle(Ev::Shutdown);
            while !b.s.finished() {
                cws.push(b.cw);
                assert!(cws.len() < 100, "{from:?}: shutdown does not finish");
                b.cycle(Ev::Follow);
            }
            assert_eq!(cws, want, "{from:?}");
            assert_eq!(b.s.controlword(), None, "{from:?}: nothing sent once done");
            assert_eq!(b.s.state().name(), "stopped");
        }
    }

    #[test]
    fn targets_follow_the_drives_except_when_enabled_or_holding_at_shutdown() {
        let table = [
            (Init, true),
            (Enabling(E::Nmt), true),
            (Enabling(E::Enable), true),
            (Holding, false),
            (Running, false),
            (Faulted, true),
            (Stopped(HOLD), false),
            (Stopped(HOLD_QS), false),
            (Stopped(StopPhase::Shutdown), true),
            (Stopped(StopPhase::Disable), true),
            (Stopped(StopPhase::Done), true),
        ];
        for (m, follow) in table {
            assert_eq!(reach(Start::At(m)).s.targets_follow_drives(), follow, "{m:?}");
        }
    }
}
