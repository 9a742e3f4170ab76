//! A simulated CiA 402 drive, a CANopen slave to the letter of CiA 301 and CiA 402 as far
//! as the master uses them: plain state driven by the frames it receives
//! ([`DriveSim::on_frame`]) and by simulated time ([`DriveSim::tick`]); it emits its frames
//! through a callback. No clock, no I/O, no allocation: the caller says what time it is, so
//! tests are exact.
//!
//! What it implements:
//!
//! - **Object dictionary**: the fixed table of [`super::od`] (device type, error register,
//!   device name, heartbeat consumer and producer, identity, RPDO1 / TPDO1 communication and
//!   mapping, controlword, statusword, modes of operation and display, position actual,
//!   target position, homing method, interpolation time period).
//! - **SDO server** ([`super::sdo_server`]): expedited and segmented, upload and download,
//!   toggle checked, CiA 301 abort codes; served in pre-operational and operational, not
//!   in stopped.
//! - **NMT**: initialising, then the boot-up message (0x700 + node, `[0x00]`) on the next
//!   tick, then pre-operational; start, stop, enter pre-operational; reset communication
//!   (0x82) restores the communication objects (0x1000..0x1FFF) to their defaults and boots
//!   again; reset node (0x81) restores every object, the power state (switch on disabled),
//!   the mode (0) and the home (the position actual is the encoder's again), keeps the
//!   encoder position, and boots again. The heartbeat (0x1017 \[ms\], default
//!   `drive.heartbeat_ms`; 0 = none) carries the NMT state; writing 0x1017 starts the new
//!   period from the write.
//! - **PDOs as mapped**: RPDO1 is received on the COB-ID of 0x1400:1 while its bit 31 is
//!   clear and only in operational, and decoded per 0x1600 (controlword, target position);
//!   one whose length differs from the mapping's is not processed, and the drive sends
//!   EMCY 0x8210 (once, until a correct one arrives, then EMCY 0x0000). With transmission
//!   type 0..=240 its data is applied at the next SYNC (CiA 301 synchronous), with 254 /
//!   255 (the default) on reception. TPDO1 is encoded per 0x1A00 on its COB-ID while valid
//!   and operational: type n in 1..=240 on every n-th SYNC, type 0 on a SYNC when its data
//!   changed, 254 / 255 at a tick when its data changed; sampled at the SYNC, before that
//!   SYNC applies the RPDO data it was holding. The defaults are 6-byte PDOs
//!   (controlword + target; statusword + position actual), so a master that maps nothing
//!   sees section 7's frames.
//! - **Heartbeat consumer** (0x1016:1, producer node << 16 | time \[ms\]): monitoring starts
//!   when a heartbeat (any 1-byte frame on 0x700 + producer, boot-up included) is heard;
//!   silence longer than the time is a heartbeat error: EMCY 0x8130 (error register 0x01),
//!   then in operation enabled or quick stop active the drive is in quick stop active and
//!   decelerates at its acceleration limit to a standstill, ignoring the controlword, then
//!   enters fault; in any other state it enters fault at once. The error register's bit 0
//!   is set from the error on. A fault reset (controlword bit 7 rising) brings it to switch
//!   on disabled; monitoring restarts at the next heartbeat heard. Writing 0x1016:1 or a
//!   reset stops monitoring until a heartbeat is heard.
//! - **CiA 402 power state machine** with the statusword's state bits and voltage enabled
//!   (0x0010). Mode 8 (CSP): in operation enabled the position follows the target 0x607A
//!   with limited speed and acceleration; a following error beyond the limit trips a fault
//!   (EMCY 0x8611, statusword bit 13). The fault reaction is instantaneous (the motor
//!   stops; fault reaction active is never reported). A quick stop decelerates at the
//!   acceleration limit and holds in quick stop active. Enabling, or switching 0x6060 to 8,
//!   sets the target to the position actual, so nothing moves.
//! - **Homing, mode 6**, methods 37 and 35 (both "current position"): in operation enabled
//!   a rising edge of controlword bit 4 makes the current position home (0x6064 reads 0
//!   from then on: an offset on the encoder; the motor does not move). In mode 6 the
//!   statusword has bit 10 (target reached: homing not started, or done) and, once homed,
//!   bit 12 (homing attained); bit 13 is the homing error, never set by these methods.
//!   The motor holds in mode 6.
//! - **Injected faults** ([`Fault`]): silent, EMCY, a stalled motor, reboot, pre-operational
//!   by itself, SDO aborts on one index, bus-off.

use super::od::{self, Comm, ObjectDef, Pdo};
use super::sdo_server::{Dictionary, MAX_VALUE, SdoServer};
use crate::can::CanFrame;
use crate::can::cia402::{self, ControlCommand, DriveState, Emcy, NmtCommand, NmtState};
use crate::can::od as cod;
use crate::can::sdo::{self, ABORT_NOT_STORED};
use crate::config::DriveConfig;

/// EMCY 0x8130: heartbeat (life guard) error, the consumer's producer fell silent.
pub const EMCY_HEARTBEAT: u16 = 0x8130;
/// EMCY 0x8210: PDO not processed due to a length error.
pub const EMCY_PDO_LENGTH: u16 = 0x8210;

/// A fault to inject into a simulated drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Fault {
    /// The drive falls silent: sends nothing (no heartbeat, TPDO, SDO answer) and ignores every frame.
    Silent,
    /// The drive sends EMCY with this error code and enters fault; a fault reset is refused until cleared.
    Emcy(u16),
    /// The motor stalls, so the following error trips once the target moves beyond the limit.
    FollowingError,
    /// The drive resets as on power loss: a node reset (boot-up again, switch on disabled,
    /// every object at its default), the encoder position kept. Happens once, at injection.
    Reboot,
    /// The drive enters pre-operational by itself (its heartbeat says 0x7F; PDOs stop). Once.
    NmtPreOperational,
    /// Every SDO access to this object index is aborted with 0x08000020 (data cannot be
    /// transferred or stored), until cleared.
    SdoAbort(u16),
    /// The drive's CAN controller goes bus-off: it neither sends nor receives for the rest
    /// of the run (a clear does not bring it back).
    BusOff,
}

/// The lasting faults injected into a drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Injected {
    /// [`Fault::Silent`].
    pub silent: bool,
    /// [`Fault::FollowingError`]: the motor stalls.
    pub stalled: bool,
    /// [`Fault::Emcy`]: the cause, present until cleared.
    pub emcy: Option<u16>,
    /// [`Fault::SdoAbort`]: the refused index.
    pub sdo_abort: Option<u16>,
    /// [`Fault::BusOff`].
    pub bus_off: bool,
}

/// The limits of one simulated drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveLimits {
    /// Heartbeat period \[s\] (0x1017's default, rounded to ms).
    pub heartbeat_s: f64,
    /// Following error limit \[counts\].
    pub following_error_limit: u32,
    /// Speed limit \[counts/s\].
    pub max_velocity: f64,
    /// Acceleration limit \[counts/s^2\].
    pub max_acceleration: f64,
}

impl From<&DriveConfig> for DriveLimits {
    fn from(d: &DriveConfig) -> Self {
        DriveLimits {
            heartbeat_s: f64::from(d.heartbeat_ms) * 1e-3,
            following_error_limit: d.following_error_limit,
            max_velocity: d.max_velocity,
            max_acceleration: d.max_acceleration,
        }
    }
}

impl DriveLimits {
    /// 0x1017's default \[ms\]: the heartbeat period, rounded, at most 65 535.
    pub fn heartbeat_ms(&self) -> u16 {
        (self.heartbeat_s * 1e3).round().clamp(0.0, f64::from(u16::MAX)) as u16
    }
}

/// NMT state of the simulated node, including the initialising state before boot-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Nmt {
    Initialising,
    PreOperational,
    Operational,
    Stopped,
}

/// What one RPDO1 carried, by the mapping in force when it came.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct Received {
    controlword: Option<u16>,
    target: Option<i32>,
}

/// One simulated CiA 402 drive; see the module documentation for the model.
#[derive(Debug, Clone)]
pub struct DriveSim {
    node: u8,
    limits: DriveLimits,
    nmt: Nmt,
    state: DriveState,
    /// 0x6060 (0 until set).
    mode: i8,
    controlword: u16,
    /// 0x607A \[counts\], in the frame of 0x6064.
    target: i32,
    /// The motor's encoder position \[counts\].
    pos: f64,
    vel: f64,
    /// Encoder counts at the home position: 0x6064 = encoder - home.
    home: i32,
    homed: bool,
    following_error: bool,
    comm: Comm,
    /// 0x6098.
    homing_method: i8,
    /// 0x60C2:1, 0x60C2:2.
    interpolation: (u8, i8),
    sdo: SdoServer,
    injected: Injected,
    pending_emcy: Option<u16>,
    next_heartbeat_s: f64,
    now_s: f64,
    /// When the consumer last heard its producer \[s\]; `None`: not monitoring.
    heard_s: Option<f64>,
    /// A heartbeat error's quick stop: fault once stopped.
    stop_then_fault: bool,
    /// A synchronous RPDO's data, for the next SYNC.
    latched: Option<Received>,
    rpdo_length_error: bool,
    /// SYNCs since TPDO1 was last sent (types 1..=240).
    syncs: u8,
    /// TPDO1's last data and length (types 0, 254, 255 send on change).
    tpdo_last: Option<([u8; 8], u8)>,
}

impl DriveSim {
    /// A powered drive of node `node` (1..=127), at position 0, that boots on its first tick.
    pub fn new(node: u8, limits: DriveLimits) -> Self {
        DriveSim {
            node,
            limits,
            nmt: Nmt::Initialising,
            state: DriveState::SwitchOnDisabled,
            mode: 0,
            controlword: 0,
            target: 0,
            pos: 0.0,
            vel: 0.0,
            home: 0,
            homed: false,
            following_error: false,
            comm: Comm::defaults(node, limits.heartbeat_ms()),
            homing_method: cod::HOMING_CURRENT_POSITION,
            interpolation: (1, -3),
            sdo: SdoServer::default(),
            injected: Injected::default(),
            pending_emcy: None,
            next_heartbeat_s: 0.0,
            now_s: 0.0,
            heard_s: None,
            stop_then_fault: false,
            latched: None,
            rpdo_length_error: false,
            syncs: 0,
            tpdo_last: None,
        }
    }

    /// The same drive starting at `counts` \[counts\] (its encoder position at power-up).
    pub fn with_position(mut self, counts: i32) -> Self {
        self.pos = f64::from(counts);
        self.target = self.position();
        self
    }

    /// CANopen node id.
    pub fn node(&self) -> u8 {
        self.node
    }

    /// The motor's encoder position \[counts\]: the position actual plus the home.
    pub fn encoder(&self) -> i32 {
        self.pos.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }

    /// Position actual, 0x6064 \[counts\]: the encoder less the home.
    pub fn position(&self) -> i32 {
        (i64::from(self.encoder()) - i64::from(self.home)).clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
    }

    /// The encoder position taken as home by the last homing (0 before) \[counts\].
    pub fn home(&self) -> i32 {
        self.home
    }

    /// Actual velocity \[counts/s\].
    pub fn velocity(&self) -> f64 {
        self.vel
    }

    /// The target the drive follows in operation enabled, 0x607A \[counts\].
    pub fn target(&self) -> i32 {
        self.target
    }

    /// CiA 402 power state.
    pub fn state(&self) -> DriveState {
        self.state
    }

    /// Mode of operation, 0x6060 (0 until set; 8 = CSP, 6 = homing).
    pub fn mode(&self) -> i8 {
        self.mode
    }

    /// NMT state as the heartbeat reports it; `None` before boot-up.
    pub fn nmt_state(&self) -> Option<NmtState> {
        match self.nmt {
            Nmt::Initialising => None,
            Nmt::PreOperational => Some(NmtState::PreOperational),
            Nmt::Operational => Some(NmtState::Operational),
            Nmt::Stopped => Some(NmtState::Stopped),
        }
    }

    /// The communication parameters in force (heartbeats, RPDO1, TPDO1).
    pub fn comm(&self) -> &Comm {
        &self.comm
    }

    /// The lasting faults injected.
    pub fn injected(&self) -> Injected {
        self.injected
    }

    /// Error register, 0x1001: bit 0 (generic error) while in fault, or in a heartbeat
    /// error's quick stop on its way there.
    pub fn error_register(&self) -> u8 {
        u8::from(matches!(self.state, DriveState::Fault | DriveState::FaultReactionActive) || self.stop_then_fault)
    }

    /// Statusword, 0x6041: state bits, voltage enabled (0x0010); in mode 6 target reached
    /// (0x0400) and homing attained (0x1000) once homed; otherwise following error (0x2000).
    pub fn statusword(&self) -> u16 {
        let mut sw = self.state.statusword_bits();
        if matches!(
            self.state,
            DriveState::ReadyToSwitchOn
                | DriveState::SwitchedOn
                | DriveState::OperationEnabled
                | DriveState::QuickStopActive
        ) {
            sw |= cia402::SW_VOLTAGE_ENABLED;
        }
        if self.mode == cod::MODE_HOMING {
            // Method 35 / 37 completes at once: "not started" and "done" both have bit 10.
            sw |= cod::SW_TARGET_REACHED;
            if self.homed {
                sw |= cod::SW_HOMING_ATTAINED;
            }
        } else if self.following_error {
            sw |= cia402::SW_FOLLOWING_ERROR;
        }
        sw
    }

    /// Inject a fault: an EMCY is sent and entered on the next tick; a reboot and the
    /// pre-operational state happen now; the others last until [`DriveSim::clear_fault`]
    /// (bus-off for good).
    pub fn inject(&mut self, fault: Fault) {
        match fault {
            Fault::Silent => self.injected.silent = true,
            Fault::Emcy(code) => {
                self.injected.emcy = Some(code);
                self.pending_emcy = Some(code);
            }
            Fault::FollowingError => self.injected.stalled = true,
            Fault::Reboot => self.reset_node(),
            Fault::NmtPreOperational => {
                if matches!(self.nmt, Nmt::Operational | Nmt::Stopped) {
                    self.enter_pre_operational();
                }
            }
            Fault::SdoAbort(index) => self.injected.sdo_abort = Some(index),
            Fault::BusOff => self.injected.bus_off = true,
        }
    }

    /// Remove the injected faults but bus-off (a drive in fault still needs a fault reset).
    pub fn clear_fault(&mut self) {
        self.injected = Injected { bus_off: self.injected.bus_off, ..Injected::default() };
        self.pending_emcy = None;
    }

    /// Remove an injected EMCY's cause only.
    pub fn clear_emcy(&mut self) {
        self.injected.emcy = None;
        self.pending_emcy = None;
    }

    fn silent(&self) -> bool {
        self.injected.silent || self.injected.bus_off
    }

    fn heartbeat_period_s(&self) -> f64 {
        f64::from(self.comm.heartbeat_ms) * 1e-3
    }

    /// React to one received frame at time `now_s` \[s\]; answers go to `out`.
    pub fn on_frame(&mut self, f: &CanFrame, now_s: f64, out: &mut impl FnMut(CanFrame)) {
        self.now_s = now_s;
        if self.silent() || self.nmt == Nmt::Initialising || f.rtr {
            return;
        }
        let id = f.id;
        if id == cia402::NMT_ID {
            if let (2, Some(cmd)) = (f.len, NmtCommand::from_byte(f.data[0])) {
                if f.data[1] == 0 || f.data[1] == self.node {
                    self.on_nmt(cmd);
                }
            }
        } else if id == cia402::SYNC_ID && f.len <= 1 {
            self.on_sync(out);
        } else if id == cia402::SDO_RX_BASE + u16::from(self.node) {
            if self.nmt != Nmt::Stopped {
                // The server answers from the drive's objects: take it out for the call.
                let mut sdo = std::mem::take(&mut self.sdo);
                sdo.on_request(self.node, f, self, out);
                self.sdo = sdo;
            }
        } else if self.nmt == Nmt::Operational && self.comm.rpdo.valid() && id == self.comm.rpdo.can_id() {
            self.on_rpdo(f, out);
        } else if let Some((producer, _)) = self.comm.consumer() {
            if id == cia402::HEARTBEAT_BASE + u16::from(producer) && f.len == 1 {
                self.heard_s = Some(now_s);
            }
        }
    }

    fn enter_pre_operational(&mut self) {
        self.nmt = Nmt::PreOperational;
        self.latched = None;
    }

    fn on_nmt(&mut self, command: NmtCommand) {
        match command {
            NmtCommand::Start => {
                if self.nmt != Nmt::Operational {
                    self.syncs = 0;
                    self.tpdo_last = None;
                }
                self.nmt = Nmt::Operational;
            }
            NmtCommand::Stop => {
                self.nmt = Nmt::Stopped;
                self.latched = None;
                self.sdo.reset();
            }
            NmtCommand::EnterPreOperational => self.enter_pre_operational(),
            NmtCommand::ResetCommunication => self.reset_communication(),
            NmtCommand::ResetNode => self.reset_node(),
        }
    }

    /// NMT reset communication: 0x1000..0x1FFF at their defaults, no transfer, no PDO
    /// state; boot-up at the next tick.
    fn reset_communication(&mut self) {
        self.comm = Comm::defaults(self.node, self.limits.heartbeat_ms());
        self.sdo.reset();
        self.heard_s = None;
        self.latched = None;
        self.rpdo_length_error = false;
        self.syncs = 0;
        self.tpdo_last = None;
        self.nmt = Nmt::Initialising;
    }

    /// NMT reset node (or a power cycle): every object at its default, the encoder kept,
    /// the injected faults kept; boot-up at the next tick.
    fn reset_node(&mut self) {
        let (encoder, injected) = (self.encoder(), self.injected);
        *self = DriveSim::new(self.node, self.limits).with_position(encoder);
        self.injected = injected;
    }

    /// SYNC: TPDO1 if due (sampled now), then the synchronous RPDO1 data held since the last.
    fn on_sync(&mut self, out: &mut impl FnMut(CanFrame)) {
        if self.nmt != Nmt::Operational {
            return;
        }
        let t = self.comm.tpdo;
        if t.valid() {
            match t.transmission {
                0 => self.send_tpdo(true, out),
                n @ 1..=240 => {
                    self.syncs = self.syncs.saturating_add(1);
                    if self.syncs >= n {
                        self.syncs = 0;
                        self.send_tpdo(false, out);
                    }
                }
                _ => {}
            }
        }
        if let Some(rx) = self.latched.take() {
            self.apply(rx, out);
        }
    }

    /// TPDO1 as mapped; with `on_change`, only when its data differ from the last sent.
    fn send_tpdo(&mut self, on_change: bool, out: &mut impl FnMut(CanFrame)) {
        let t = self.comm.tpdo;
        let mut data = [0u8; 8];
        let mut at = 0;
        for &e in t.mapped() {
            let (index, sub, bits) = cod::unmapping(e);
            let n = usize::from(bits / 8).min(8 - at);
            data[at..at + n].copy_from_slice(&self.value(index, sub).to_le_bytes()[..n]);
            at += n;
        }
        let len = at as u8;
        if on_change && self.tpdo_last == Some((data, len)) {
            return;
        }
        self.tpdo_last = Some((data, len));
        out(CanFrame { id: t.can_id(), len, data, rtr: false });
    }

    /// RPDO1 on its COB-ID: decoded per the mapping, applied now or at the next SYNC.
    fn on_rpdo(&mut self, f: &CanFrame, out: &mut impl FnMut(CanFrame)) {
        let p: Pdo = self.comm.rpdo;
        if usize::from(f.len) != p.len() {
            if !self.rpdo_length_error {
                self.rpdo_length_error = true;
                self.send_emcy(EMCY_PDO_LENGTH, out);
            }
            return;
        }
        if self.rpdo_length_error {
            self.rpdo_length_error = false;
            self.send_emcy(cia402::EMCY_NO_ERROR, out);
        }
        let mut rx = Received::default();
        let mut at = 0;
        for &e in p.mapped() {
            let (index, _, bits) = cod::unmapping(e);
            let n = usize::from(bits / 8);
            let mut b = [0u8; 4];
            b[..n].copy_from_slice(&f.data[at..at + n]);
            at += n;
            let v = u32::from_le_bytes(b);
            match index {
                cod::CONTROLWORD => rx.controlword = Some(v as u16),
                cod::TARGET_POSITION => rx.target = Some(v as i32),
                _ => {}
            }
        }
        if p.transmission <= 240 {
            self.latched = Some(rx);
        } else {
            self.apply(rx, out);
        }
    }

    /// An RPDO's data: the controlword, then the target if the drive is (now) enabled.
    fn apply(&mut self, rx: Received, out: &mut impl FnMut(CanFrame)) {
        if let Some(cw) = rx.controlword {
            self.on_controlword(cw, out);
        }
        if let (Some(t), DriveState::OperationEnabled) = (rx.target, self.state) {
            self.target = t;
        }
    }

    fn on_controlword(&mut self, cw: u16, out: &mut impl FnMut(CanFrame)) {
        use DriveState::*;
        let prev = self.controlword;
        self.controlword = cw;
        if self.stop_then_fault {
            return; // a heartbeat error's quick stop: the fault reaction ignores the controlword
        }
        if matches!(self.state, Fault | FaultReactionActive) {
            let rising = cw & cia402::CW_FAULT_RESET != 0 && prev & cia402::CW_FAULT_RESET == 0;
            if rising && self.injected.emcy.is_none() {
                self.state = SwitchOnDisabled;
                self.following_error = false;
                self.send_emcy(cia402::EMCY_NO_ERROR, out);
            }
            return;
        }
        let Some(cmd) = ControlCommand::from_controlword(cw) else {
            return;
        };
        let next = match (self.state, cmd) {
            (SwitchOnDisabled, ControlCommand::Shutdown) => ReadyToSwitchOn,
            (ReadyToSwitchOn, ControlCommand::SwitchOn) => SwitchedOn,
            (ReadyToSwitchOn | SwitchedOn | QuickStopActive, ControlCommand::EnableOperation) => OperationEnabled,
            (SwitchedOn | OperationEnabled, ControlCommand::Shutdown) => ReadyToSwitchOn,
            (OperationEnabled, ControlCommand::SwitchOn) => SwitchedOn,
            (OperationEnabled, ControlCommand::QuickStop) => QuickStopActive,
            (ReadyToSwitchOn | SwitchedOn | OperationEnabled | QuickStopActive, ControlCommand::DisableVoltage) => {
                SwitchOnDisabled
            }
            (ReadyToSwitchOn | SwitchedOn, ControlCommand::QuickStop) => SwitchOnDisabled,
            (s, _) => s,
        };
        if next == OperationEnabled && self.state != OperationEnabled {
            // Enabling starts from where the motor is: the demand is the actual position.
            self.target = self.position();
        }
        if !matches!(next, OperationEnabled | QuickStopActive) {
            self.vel = 0.0;
        }
        self.state = next;
        let start = cw & cod::CW_HOMING_START != 0 && prev & cod::CW_HOMING_START == 0;
        if start && self.state == OperationEnabled && self.mode == cod::MODE_HOMING {
            // Methods 35 and 37: the current position is home; the motor does not move.
            self.home = self.encoder();
            self.target = 0;
            self.homed = true;
        }
    }

    fn send_emcy(&self, code: u16, out: &mut impl FnMut(CanFrame)) {
        if matches!(self.nmt, Nmt::PreOperational | Nmt::Operational) && !self.silent() {
            let register = self.error_register();
            out(cia402::emcy(self.node, &Emcy { code, register, manufacturer: [0; 5] }));
        }
    }

    fn enter_fault(&mut self, code: u16, out: &mut impl FnMut(CanFrame)) {
        self.state = DriveState::Fault;
        self.vel = 0.0;
        self.send_emcy(code, out);
    }

    /// The consumer's producer fell silent: EMCY 0x8130 and the reaction of the module docs.
    fn heartbeat_lost(&mut self, out: &mut impl FnMut(CanFrame)) {
        match self.state {
            DriveState::OperationEnabled | DriveState::QuickStopActive => {
                self.state = DriveState::QuickStopActive;
                self.stop_then_fault = true;
            }
            DriveState::Fault | DriveState::FaultReactionActive => {}
            _ => {
                self.state = DriveState::Fault;
                self.vel = 0.0;
            }
        }
        self.send_emcy(EMCY_HEARTBEAT, out);
    }

    /// Advance simulated time to `now_s` \[s\] by `dt` \[s\]: boot, motion, following error,
    /// the heartbeat consumer, the heartbeat, event-driven TPDO1.
    pub fn tick(&mut self, now_s: f64, dt: f64, out: &mut impl FnMut(CanFrame)) {
        self.now_s = now_s;
        if self.nmt == Nmt::Initialising {
            if self.silent() {
                return;
            }
            out(cia402::heartbeat(self.node, NmtState::BootUp));
            self.nmt = Nmt::PreOperational;
            self.next_heartbeat_s = now_s + self.heartbeat_period_s();
        }
        if let Some(code) = self.pending_emcy.take() {
            self.enter_fault(code, out);
        }
        if dt.is_finite() && dt > 0.0 {
            self.integrate(dt);
        }
        if self.state == DriveState::OperationEnabled && self.mode == cia402::MODE_CSP {
            let e = (i64::from(self.target) - i64::from(self.position())).unsigned_abs();
            if e > u64::from(self.limits.following_error_limit) {
                self.following_error = true;
                self.enter_fault(cia402::EMCY_FOLLOWING_ERROR, out);
            }
        }
        if let (Some((_, ms)), Some(heard)) = (self.comm.consumer(), self.heard_s) {
            if now_s - heard > f64::from(ms) * 1e-3 {
                self.heard_s = None;
                self.heartbeat_lost(out);
            }
        }
        if self.stop_then_fault && self.vel == 0.0 {
            self.stop_then_fault = false;
            self.state = DriveState::Fault;
        }
        let period = self.heartbeat_period_s();
        if period > 0.0 && now_s >= self.next_heartbeat_s {
            if let (false, Some(state)) = (self.silent(), self.nmt_state()) {
                out(cia402::heartbeat(self.node, state));
            }
            self.next_heartbeat_s += period;
            if self.next_heartbeat_s <= now_s {
                self.next_heartbeat_s = now_s + period;
            }
        }
        let t = self.comm.tpdo;
        if self.nmt == Nmt::Operational && t.valid() && t.transmission >= 254 && !self.silent() {
            self.send_tpdo(true, out);
        }
    }

    /// Move the motor for `dt` \[s\]: toward the target in CSP, braking in quick stop, else held.
    fn integrate(&mut self, dt: f64) {
        let stalled = self.injected.stalled;
        let goal = match self.state {
            DriveState::OperationEnabled if self.mode == cia402::MODE_CSP && !stalled => {
                Some(f64::from(self.target) + f64::from(self.home))
            }
            DriveState::QuickStopActive if !stalled => None,
            _ => {
                self.vel = 0.0;
                return;
            }
        };
        let (vmax, a) = (self.limits.max_velocity, self.limits.max_acceleration);
        let v_des = match goal {
            Some(x) => {
                let e = x - self.pos;
                // Fastest speed from which the motor can still stop at the target.
                e.signum() * vmax.min((2.0 * a * e.abs()).sqrt()).min(e.abs() / dt)
            }
            None => 0.0,
        };
        self.vel += (v_des - self.vel).clamp(-a * dt, a * dt);
        self.pos += self.vel * dt;
    }

    /// The value of a fixed-size object as little-endian bits (0 for the device name).
    fn value(&self, index: u16, sub: u8) -> u32 {
        let pdo = |p: &Pdo, map: bool| match (map, sub) {
            (false, 0) => 2,
            (false, 1) => p.cob_id,
            (false, _) => u32::from(p.transmission),
            (true, 0) => u32::from(p.count),
            (true, s) => p.entries[usize::from(s - 1).min(od::MAX_ENTRIES - 1)],
        };
        match index {
            cod::DEVICE_TYPE => od::DEVICE_TYPE,
            cod::ERROR_REGISTER => u32::from(self.error_register()),
            cod::HEARTBEAT_CONSUMER if sub == 0 => 1,
            cod::HEARTBEAT_CONSUMER => self.comm.consumer,
            cod::HEARTBEAT_PRODUCER => u32::from(self.comm.heartbeat_ms),
            cod::IDENTITY => match sub {
                0 => 4,
                1 => od::VENDOR_ID,
                2 => od::PRODUCT_CODE,
                3 => od::REVISION,
                _ => u32::from(self.node),
            },
            cod::RPDO1_COMM => pdo(&self.comm.rpdo, false),
            cod::RPDO1_MAP => pdo(&self.comm.rpdo, true),
            cod::TPDO1_COMM => pdo(&self.comm.tpdo, false),
            cod::TPDO1_MAP => pdo(&self.comm.tpdo, true),
            cod::CONTROLWORD => u32::from(self.controlword),
            cod::STATUSWORD => u32::from(self.statusword()),
            cod::MODES_OF_OPERATION | cod::MODES_DISPLAY => u32::from(self.mode as u8),
            cod::POSITION_ACTUAL => self.position() as u32,
            cod::TARGET_POSITION => self.target as u32,
            cod::HOMING_METHOD => u32::from(self.homing_method as u8),
            cod::INTERPOLATION_PERIOD => match sub {
                0 => 2,
                1 => u32::from(self.interpolation.0),
                _ => u32::from(self.interpolation.1 as u8),
            },
            _ => 0,
        }
    }

    /// 0x6060: 6 (homing) or 8 (CSP), else 0x06090030; to CSP from another mode, the
    /// target becomes the position actual.
    fn set_mode(&mut self, m: i8) -> Result<(), u32> {
        if !matches!(m, cod::MODE_HOMING | cia402::MODE_CSP) {
            return Err(sdo::ABORT_VALUE_RANGE);
        }
        if m == cia402::MODE_CSP && self.mode != cia402::MODE_CSP {
            self.target = self.position();
        }
        self.mode = m;
        Ok(())
    }
}

impl Dictionary for DriveSim {
    fn refused(&self, index: u16) -> Option<u32> {
        (self.injected.sdo_abort == Some(index)).then_some(ABORT_NOT_STORED)
    }

    fn read(&self, o: &ObjectDef, buf: &mut [u8; MAX_VALUE]) -> usize {
        if o.index == cod::DEVICE_NAME {
            let name = od::DEVICE_NAME.as_bytes();
            buf[..name.len()].copy_from_slice(name);
            return name.len();
        }
        let n = o.ty.size().unwrap_or(4).min(4);
        buf[..n].copy_from_slice(&self.value(o.index, o.sub).to_le_bytes()[..n]);
        n
    }

    fn write(&mut self, o: &ObjectDef, data: &[u8], out: &mut dyn FnMut(CanFrame)) -> Result<(), u32> {
        let mut b = [0u8; 4];
        let n = data.len().min(4);
        b[..n].copy_from_slice(&data[..n]);
        let v = u32::from_le_bytes(b);
        let c = &mut self.comm;
        match (o.index, o.sub) {
            (cod::HEARTBEAT_CONSUMER, _) => {
                c.set_consumer(v)?;
                self.heard_s = None;
            }
            (cod::HEARTBEAT_PRODUCER, _) => {
                c.heartbeat_ms = v as u16;
                self.next_heartbeat_s = self.now_s + self.heartbeat_period_s();
            }
            (cod::RPDO1_COMM, 1) => {
                c.rpdo.set_cob_id(v)?;
                self.latched = None;
                self.rpdo_length_error = false;
            }
            (cod::RPDO1_COMM, _) => c.rpdo.set_transmission(v as u8)?,
            (cod::RPDO1_MAP, 0) => c.rpdo.set_count(v as u8)?,
            (cod::RPDO1_MAP, s) => c.rpdo.set_entry(s, v)?,
            (cod::TPDO1_COMM, 1) => {
                c.tpdo.set_cob_id(v)?;
                self.syncs = 0;
                self.tpdo_last = None;
            }
            (cod::TPDO1_COMM, _) => c.tpdo.set_transmission(v as u8)?,
            (cod::TPDO1_MAP, 0) => c.tpdo.set_count(v as u8)?,
            (cod::TPDO1_MAP, s) => c.tpdo.set_entry(s, v)?,
            (cod::CONTROLWORD, _) => self.on_controlword(v as u16, &mut |f| out(f)),
            (cod::MODES_OF_OPERATION, _) => self.set_mode(v as u8 as i8)?,
            (cod::TARGET_POSITION, _) => self.target = v as i32,
            (cod::HOMING_METHOD, _) => match v as u8 as i8 {
                m @ (cod::HOMING_CURRENT_POSITION_OLD | cod::HOMING_CURRENT_POSITION) => self.homing_method = m,
                _ => return Err(sdo::ABORT_VALUE_RANGE),
            },
            (cod::INTERPOLATION_PERIOD, 1) => self.interpolation.0 = v as u8,
            (cod::INTERPOLATION_PERIOD, _) => self.interpolation.1 = v as u8 as i8,
            _ => return Err(sdo::ABORT_READ_ONLY),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::cia402::{CW_ENABLE_OPERATION, CW_FAULT_RESET, CW_SHUTDOWN, CW_SWITCH_ON, rpdo1, sync};
    use crate::can::od::{PDO_OFF, RPDO1_ENTRIES, TPDO1_ENTRIES, mapping};
    use crate::can::sdo::{ABORT_DEVICE_STATE, ABORT_NOT_MAPPABLE, ABORT_PDO_LENGTH};
    use crate::can::sdo::{SdoAbort, Step, Transfer};

    /// The compiled-in `[drive]`: heartbeat 100 ms, following error limit 20 000 counts,
    /// 2e6 counts/s, 2e8 counts/s^2.
    const LIMITS: DriveLimits =
        DriveLimits { heartbeat_s: 0.1, following_error_limit: 20_000, max_velocity: 2e6, max_acceleration: 2e8 };
    const DT: f64 = 1e-3;
    const NODE: u8 = 5;

    /// Drive node 5 in simulated time, 1 ms a tick.
    struct Bench {
        d: DriveSim,
        t: f64,
    }

    impl Bench {
        /// Booted at t = 0 (its boot-up taken), pre-operational, at position 1000; then
        /// half a tick on, so that no tick falls on a heartbeat time.
        fn new() -> Bench {
            let mut b = Bench { d: DriveSim::new(NODE, LIMITS).with_position(1000), t: 0.0 };
            assert_eq!(b.tick(0.0), [cia402::heartbeat(NODE, NmtState::BootUp)]);
            assert!(b.tick(DT / 2.0).is_empty());
            b
        }

        fn tick(&mut self, dt: f64) -> Vec<CanFrame> {
            self.t += dt;
            let mut out = Vec::new();
            self.d.tick(self.t, dt, &mut |f| out.push(f));
            out
        }

        /// `f` received now; the answers.
        fn hear(&mut self, f: CanFrame) -> Vec<CanFrame> {
            let mut out = Vec::new();
            self.d.on_frame(&f, self.t, &mut |f| out.push(f));
            out
        }

        /// One SDO transfer with the master's own client, to its end.
        fn sdo(&mut self, mut t: Transfer, first: CanFrame) -> Result<Transfer, SdoAbort> {
            let mut req = first;
            for _ in 0..64 {
                let answers = self.hear(req);
                assert_eq!(answers.len(), 1, "{answers:?}");
                match t.on_frame(&answers[0]) {
                    Step::Send(f) => req = f,
                    Step::Done => return Ok(t),
                    Step::Failed(a, _) => return Err(a),
                    Step::Ignored => panic!("an answer the client ignores: {:?}", answers[0]),
                }
            }
            panic!("no end in 64 frames");
        }

        fn read(&mut self, index: u16, sub: u8) -> Result<u32, u32> {
            let (t, f) = Transfer::upload(NODE, index, sub);
            self.sdo(t, f).map(|t| t.data().as_u32()).map_err(|a| a.code)
        }

        fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), u32> {
            let (t, f) = Transfer::download(NODE, index, sub, data).unwrap();
            self.sdo(t, f).map(|_| ()).map_err(|a| a.code)
        }

        fn write32(&mut self, index: u16, sub: u8, v: u32) -> Result<(), u32> {
            self.write(index, sub, &v.to_le_bytes())
        }

        fn nmt(&mut self, cmd: NmtCommand) -> Vec<CanFrame> {
            self.hear(cia402::nmt(cmd, NODE))
        }

        /// Operational, mode 8, operation enabled (by RPDO1, default mapping).
        fn enabled() -> Bench {
            let mut b = Bench::new();
            b.write(cod::MODES_OF_OPERATION, 0, &[8]).unwrap();
            b.nmt(NmtCommand::Start);
            for cw in [CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION] {
                b.hear(rpdo1(NODE, cw, 0));
            }
            assert_eq!(b.d.state(), DriveState::OperationEnabled);
            b
        }
    }

    fn emcy_code(f: &CanFrame) -> Option<u16> {
        (f.id == 0x080 + u16::from(NODE) && f.len == 8).then(|| u16::from_le_bytes([f.data[0], f.data[1]]))
    }

    #[test]
    fn boot_up_then_heartbeats_that_carry_the_nmt_state() {
        let mut b = Bench::new();
        let beats = |b: &mut Bench, ms: u32| -> Vec<u8> {
            (0..ms).flat_map(|_| b.tick(DT)).filter(|f| f.id == 0x705).map(|f| f.data[0]).collect()
        };
        assert_eq!(beats(&mut b, 100), [0x7F]);
        b.nmt(NmtCommand::Start);
        assert_eq!(beats(&mut b, 100), [0x05]);
        b.nmt(NmtCommand::Stop);
        assert_eq!(beats(&mut b, 100), [0x04]);
        // Stopped: no SDO answer; NMT still heard.
        assert!(b.hear(cia402::sdo_upload_request(NODE, 0x1000, 0)).is_empty());
        b.hear(cia402::nmt(NmtCommand::EnterPreOperational, 0));
        assert_eq!(beats(&mut b, 100), [0x7F]);
        // 0x1017: the period from the write on; 0 = none.
        b.write(cod::HEARTBEAT_PRODUCER, 0, &50u16.to_le_bytes()).unwrap();
        assert_eq!(b.read(cod::HEARTBEAT_PRODUCER, 0), Ok(50));
        assert_eq!(beats(&mut b, 190), [0x7F; 3]);
        b.write(cod::HEARTBEAT_PRODUCER, 0, &0u16.to_le_bytes()).unwrap();
        assert!(beats(&mut b, 500).is_empty());
    }

    #[test]
    fn the_identity_and_the_device_name_read_as_the_eds_says() {
        let mut b = Bench::new();
        assert_eq!(b.read(0x1000, 0), Ok(0x0002_0192));
        assert_eq!(b.read(0x1001, 0), Ok(0));
        let id: Vec<_> = (0..=4).map(|s| b.read(0x1018, s).unwrap()).collect();
        assert_eq!(id, [4, 0x0ABC, 0x0402, 0x0001_0000, u32::from(NODE)]);
        for (index, sub, v) in [
            (0x1016, 0, 1),
            (0x1016, 1, 0),
            (0x1017, 0, 100),
            (0x1400, 0, 2),
            (0x1400, 1, 0x205),
            (0x1400, 2, 0xFF),
            (0x1600, 0, 2),
            (0x1600, 1, 0x6040_0010),
            (0x1600, 2, 0x607A_0020),
            (0x1600, 3, 0),
            (0x1600, 4, 0),
            (0x1800, 0, 2),
            (0x1800, 1, 0x185),
            (0x1800, 2, 1),
            (0x1A00, 0, 2),
            (0x1A00, 1, 0x6041_0010),
            (0x1A00, 2, 0x6064_0020),
            (0x1A00, 4, 0),
            (0x6041, 0, 0x0040),
            (0x6060, 0, 0),
            (0x6061, 0, 0),
            (0x6064, 0, 1000),
            (0x607A, 0, 1000),
            (0x6098, 0, 37),
            (0x60C2, 0, 2),
            (0x60C2, 1, 1),
            (0x60C2, 2, 0xFD),
        ] {
            assert_eq!(b.read(index, sub), Ok(v), "{index:#06X}:{sub}");
        }
        // The name is longer than 4 bytes: a segmented upload, the toggle alternating.
        let (_, f) = Transfer::upload(NODE, 0x1008, 0);
        let first = b.hear(f);
        assert_eq!(first[0].data[..5], [0x41, 0x08, 0x10, 0x00, 37]);
        let (t, f) = Transfer::upload(NODE, 0x1008, 0);
        let t = b.sdo(t, f).unwrap();
        assert_eq!(t.data().as_slice(), b"tendon-teleop simulated CiA 402 drive");
    }

    #[test]
    fn every_abort_of_the_dictionary() {
        use crate::can::sdo::{ABORT_NO_OBJECT, ABORT_NO_SUBINDEX, ABORT_READ_ONLY, ABORT_VALUE_RANGE};
        let mut b = Bench::new();
        assert_eq!(b.read(0x2000, 0), Err(ABORT_NO_OBJECT));
        assert_eq!(b.read(0x1018, 5), Err(ABORT_NO_SUBINDEX));
        assert_eq!(b.write32(0x1000, 0, 0), Err(ABORT_READ_ONLY));
        assert_eq!(b.write(0x1008, 0, b"another name"), Err(ABORT_READ_ONLY), "const, segmented");
        assert_eq!(b.write(0x1018, 0, &[4]), Err(ABORT_READ_ONLY));
        assert_eq!(b.write(0x6041, 0, &[0, 0]), Err(ABORT_READ_ONLY));
        assert_eq!(b.write(0x6060, 0, &[8, 0]), Err(sdo::ABORT_LENGTH));
        assert_eq!(b.write32(0x1017, 0, 100), Err(sdo::ABORT_LENGTH));
        assert_eq!(b.write(0x6060, 0, &[1]), Err(ABORT_VALUE_RANGE), "profile position");
        assert_eq!(b.write(0x6098, 0, &[1]), Err(ABORT_VALUE_RANGE), "a method that moves");
        assert_eq!(b.write(0x6098, 0, &[35]), Ok(()));
        assert_eq!(b.read(0x6098, 0), Ok(35));
        assert_eq!(b.write(0x1A00, 0, &[0]), Err(ABORT_DEVICE_STATE), "TPDO1 valid");
        assert_eq!(b.write32(0x1A00, 1, 0x6041_0010), Err(ABORT_DEVICE_STATE), "TPDO1 valid");
        b.write32(0x1800, 1, PDO_OFF | 0x185).unwrap();
        assert_eq!(b.write32(0x1A00, 1, 0x6041_0010), Err(ABORT_DEVICE_STATE), "count 2");
        b.write(0x1A00, 0, &[0]).unwrap();
        assert_eq!(b.write32(0x1A00, 1, 0x6060_0008), Err(ABORT_NOT_MAPPABLE), "0x6060 is not mappable");
        assert_eq!(b.write32(0x1A00, 1, 0x6040_0010), Err(ABORT_NOT_MAPPABLE), "a received object");
        for s in 1..=3 {
            b.write32(0x1A00, s, 0x6064_0020).unwrap();
        }
        assert_eq!(b.write(0x1A00, 0, &[3]), Err(ABORT_PDO_LENGTH), "96 bits");
        assert_eq!(b.write(0x1A00, 0, &[5]), Err(ABORT_VALUE_RANGE));
        assert_eq!(b.write32(0x1800, 1, 0x185 | 0x2000_0000), Err(ABORT_VALUE_RANGE), "29-bit");
        assert_eq!(b.write32(0x1016, 1, 0x0080_0064), Err(ABORT_VALUE_RANGE), "node 128");
        // The protocol's own: a toggle repeated, an unknown command.
        b.hear(cia402::sdo_upload_request(NODE, 0x1008, 0));
        b.hear(CanFrame::fixed(0x605, [0x60, 0, 0, 0, 0, 0, 0, 0]));
        let r = b.hear(CanFrame::fixed(0x605, [0x60, 0, 0, 0, 0, 0, 0, 0]));
        assert_eq!(r, [cia402::sdo_abort(NODE, 0x1008, 0, 0x0503_0000)]);
        let r = b.hear(CanFrame::fixed(0x605, [0xE0, 0x00, 0x10, 0, 0, 0, 0, 0]));
        assert_eq!(r, [cia402::sdo_abort(NODE, 0x1000, 0, 0x0504_0001)]);
    }

    /// SPEC 13 step 3 for one PDO: COB-ID off, transmission type 1, count 0, the entries,
    /// the count, the COB-ID on.
    fn map(b: &mut Bench, comm: u16, map: u16, cob: u32, entries: &[u32]) {
        b.write32(comm, 1, PDO_OFF | cob).unwrap();
        b.write(comm, 2, &[1]).unwrap();
        b.write(map, 0, &[0]).unwrap();
        for (i, &e) in entries.iter().enumerate() {
            b.write32(map, i as u8 + 1, e).unwrap();
        }
        b.write(map, 0, &[entries.len() as u8]).unwrap();
        b.write32(comm, 1, cob).unwrap();
    }

    fn tpdos(frames: &[CanFrame]) -> Vec<&[u8]> {
        frames.iter().filter(|f| f.id == 0x185).map(|f| f.payload()).collect()
    }

    #[test]
    fn the_masters_mapping_gives_6_byte_pdos_and_a_synchronous_rpdo_waits_for_sync() {
        let mut b = Bench::new();
        map(&mut b, cod::RPDO1_COMM, cod::RPDO1_MAP, 0x205, &RPDO1_ENTRIES);
        map(&mut b, cod::TPDO1_COMM, cod::TPDO1_MAP, 0x185, &TPDO1_ENTRIES);
        b.write(cod::MODES_OF_OPERATION, 0, &[8]).unwrap();
        assert!(b.hear(sync()).is_empty(), "pre-operational: no PDO");
        b.nmt(NmtCommand::Start);
        let p = 1000i32.to_le_bytes();
        assert_eq!(tpdos(&b.hear(sync())), [&[0x40, 0x00, p[0], p[1], p[2], p[3]][..]]);
        // Transmission type 1: the RPDO's data wait for the next SYNC, which first samples.
        b.hear(rpdo1(NODE, CW_SHUTDOWN, 1000));
        assert_eq!(b.d.state(), DriveState::SwitchOnDisabled);
        assert_eq!(tpdos(&b.hear(sync()))[0][..2], [0x40, 0x00]);
        assert_eq!(b.d.state(), DriveState::ReadyToSwitchOn);
        assert_eq!(tpdos(&b.hear(sync()))[0][..2], [0x31, 0x00]);
    }

    #[test]
    fn a_statusword_alone_gives_2_byte_tpdos_every_nth_sync() {
        let mut b = Bench::new();
        map(&mut b, cod::TPDO1_COMM, cod::TPDO1_MAP, 0x185, &[mapping(cod::STATUSWORD, 0, 16)]);
        b.nmt(NmtCommand::Start);
        assert_eq!(tpdos(&b.hear(sync())), [&[0x40, 0x00][..]]);
        // Type 3: every third SYNC.
        b.write(cod::TPDO1_COMM, 2, &[3]).unwrap();
        let n: Vec<usize> = (0..9).map(|_| tpdos(&b.hear(sync())).len()).collect();
        assert_eq!(n, [0, 0, 1, 0, 0, 1, 0, 0, 1]);
        // Type 255: at a tick, when the data changed; type 0: at a SYNC, when changed.
        b.write(cod::TPDO1_COMM, 2, &[255]).unwrap();
        assert_eq!(tpdos(&b.tick(DT)).len(), 0, "unchanged since the last");
        b.hear(rpdo1(NODE, CW_SHUTDOWN, 0));
        assert_eq!(tpdos(&b.tick(DT)), [&[0x31, 0x00][..]]);
        assert_eq!(tpdos(&b.tick(DT)).len(), 0, "unchanged");
        b.write(cod::TPDO1_COMM, 2, &[0]).unwrap();
        b.hear(rpdo1(NODE, CW_SWITCH_ON, 0));
        assert_eq!(tpdos(&b.tick(DT)).len(), 0, "only at a SYNC");
        assert_eq!(tpdos(&b.hear(sync())), [&[0x33, 0x00][..]]);
        assert_eq!(tpdos(&b.hear(sync())).len(), 0, "unchanged");
        // Off: nothing.
        b.write32(cod::TPDO1_COMM, 1, PDO_OFF | 0x185).unwrap();
        b.write(cod::TPDO1_COMM, 2, &[1]).unwrap();
        assert!(b.hear(sync()).is_empty());
    }

    #[test]
    fn an_rpdo_of_another_length_is_not_processed_and_the_drive_says_so() {
        let mut b = Bench::new();
        b.nmt(NmtCommand::Start);
        let short = CanFrame::fixed(0x205, [0x06, 0x00]);
        let r = b.hear(short);
        assert_eq!(r.iter().filter_map(emcy_code).collect::<Vec<_>>(), [EMCY_PDO_LENGTH]);
        assert!(b.hear(short).is_empty(), "said once");
        assert_eq!(b.d.state(), DriveState::SwitchOnDisabled, "not processed");
        // A correct one: processed, and the error is gone (EMCY 0x0000).
        let r = b.hear(rpdo1(NODE, CW_SHUTDOWN, 0));
        assert_eq!(r.iter().filter_map(emcy_code).collect::<Vec<_>>(), [0x0000]);
        assert_eq!(b.d.state(), DriveState::ReadyToSwitchOn);
        // Another COB-ID: the old one is no RPDO any more.
        map(&mut b, cod::RPDO1_COMM, cod::RPDO1_MAP, 0x305, &[mapping(cod::CONTROLWORD, 0, 16)]);
        b.write(cod::RPDO1_COMM, 2, &[255]).unwrap();
        assert!(b.hear(rpdo1(NODE, CW_SWITCH_ON, 0)).is_empty());
        assert_eq!(b.d.state(), DriveState::ReadyToSwitchOn);
        b.hear(CanFrame::fixed(0x305, [0x07, 0x00]));
        assert_eq!(b.d.state(), DriveState::SwitchedOn);
        // Pre-operational: no RPDO.
        b.nmt(NmtCommand::EnterPreOperational);
        b.hear(CanFrame::fixed(0x305, [0x06, 0x00]));
        assert_eq!(b.d.state(), DriveState::SwitchedOn);
    }

    #[test]
    fn reset_communication_restores_the_communication_objects_and_boots_again() {
        let mut b = Bench::enabled();
        b.write(cod::HEARTBEAT_PRODUCER, 0, &20u16.to_le_bytes()).unwrap();
        b.write32(cod::HEARTBEAT_CONSUMER, 1, 0x007F_012C).unwrap();
        b.write32(cod::TPDO1_COMM, 1, PDO_OFF | 0x185).unwrap();
        b.write(cod::INTERPOLATION_PERIOD, 1, &[5]).unwrap();
        assert!(b.nmt(NmtCommand::ResetCommunication).is_empty());
        assert_eq!(b.d.nmt_state(), None);
        assert!(b.hear(cia402::sdo_upload_request(NODE, 0x1000, 0)).is_empty(), "initialising");
        assert_eq!(b.tick(DT), [cia402::heartbeat(NODE, NmtState::BootUp)]);
        assert_eq!(b.d.nmt_state(), Some(NmtState::PreOperational));
        assert_eq!(*b.d.comm(), Comm::defaults(NODE, 100));
        // The application keeps its objects and its state.
        assert_eq!(b.read(cod::INTERPOLATION_PERIOD, 1), Ok(5));
        assert_eq!(b.read(cod::MODES_DISPLAY, 0), Ok(8));
        assert_eq!(b.d.state(), DriveState::OperationEnabled);
    }

    #[test]
    fn reset_node_restores_every_object_but_keeps_the_encoder() {
        let mut b = Bench::enabled();
        b.hear(rpdo1(NODE, CW_ENABLE_OPERATION, 1500));
        for _ in 0..200 {
            b.tick(DT);
        }
        assert_eq!(b.d.position(), 1500);
        b.write(cod::INTERPOLATION_PERIOD, 1, &[5]).unwrap();
        b.write32(cod::TPDO1_COMM, 1, PDO_OFF | 0x185).unwrap();
        b.nmt(NmtCommand::ResetNode);
        assert_eq!(b.tick(DT), [cia402::heartbeat(NODE, NmtState::BootUp)]);
        assert_eq!((b.d.state(), b.d.mode(), b.d.position()), (DriveState::SwitchOnDisabled, 0, 1500));
        assert_eq!(b.read(cod::INTERPOLATION_PERIOD, 1), Ok(1));
        assert_eq!(b.read(cod::TPDO1_COMM, 1), Ok(0x185));
        assert_eq!(b.read(cod::TARGET_POSITION, 0), Ok(1500));
    }

    #[test]
    fn a_silent_master_makes_the_drive_quick_stop_then_fault() {
        let mut b = Bench::enabled();
        let hb = cia402::heartbeat(0x7F, NmtState::Operational);
        // 0x1016:1 = master 0x7F, 300 ms; monitoring starts with the first heartbeat heard.
        b.write32(cod::HEARTBEAT_CONSUMER, 1, 0x7F << 16 | 300).unwrap();
        for _ in 0..1000 {
            assert!(b.tick(DT).iter().all(|f| emcy_code(f).is_none()), "not monitoring yet");
        }
        // A target ramping at 1e6 counts/s, until the drive stops following.
        let mut target = 1000;
        let mut ramp = |b: &mut Bench| {
            target += 1000;
            b.hear(rpdo1(NODE, CW_ENABLE_OPERATION, target));
        };
        for _ in 0..100 {
            ramp(&mut b);
            b.tick(DT);
        }
        assert!((b.d.velocity() - 1.0e6).abs() < 1.0);
        b.hear(hb);
        let t_heard = b.t;
        let mut emcy_at = None;
        let mut stopped_at = None;
        for _ in 0..400 {
            if emcy_at.is_none() {
                ramp(&mut b);
            }
            for f in b.tick(DT) {
                if let Some(code) = emcy_code(&f) {
                    assert_eq!((code, f.data[2]), (EMCY_HEARTBEAT, 0x01));
                    emcy_at.get_or_insert(b.t);
                }
            }
            if emcy_at.is_some() && b.d.state() == DriveState::Fault {
                stopped_at.get_or_insert(b.t);
            }
            if emcy_at.is_some() && stopped_at.is_none() {
                assert_eq!(b.d.state(), DriveState::QuickStopActive);
                assert_eq!(b.d.error_register(), 1);
                // The fault reaction ignores the controlword.
                b.hear(rpdo1(NODE, CW_ENABLE_OPERATION, 0));
            }
        }
        // Silence longer than 300 ms: the 301st tick after the heartbeat.
        let waited = emcy_at.unwrap() - t_heard;
        assert!((0.300..0.300 + 1.5 * DT).contains(&waited), "{waited}");
        // 1e6 counts/s down at 2e8 counts/s^2: 5 ticks (a sixth for the last rounding).
        let braking = stopped_at.unwrap() - emcy_at.unwrap();
        assert!((4.5 * DT..6.5 * DT).contains(&braking), "{braking}");
        assert_eq!(b.d.velocity(), 0.0);
        // A fault reset: switch on disabled.
        b.hear(rpdo1(NODE, CW_FAULT_RESET, 0));
        assert_eq!(b.d.state(), DriveState::SwitchOnDisabled);
        // Not enabled: a fault at once.
        b.hear(hb);
        let r: Vec<_> = (0..302).flat_map(|_| b.tick(DT)).filter_map(|f| emcy_code(&f)).collect();
        assert_eq!(r, [EMCY_HEARTBEAT]);
        assert_eq!(b.d.state(), DriveState::Fault);
        assert_eq!(b.read(cod::ERROR_REGISTER, 0), Ok(1));
    }

    #[test]
    fn homing_mode_6_takes_the_current_position_as_home() {
        let mut b = Bench::enabled();
        b.hear(rpdo1(NODE, CW_ENABLE_OPERATION, 5000));
        for _ in 0..200 {
            b.tick(DT);
        }
        assert_eq!(b.d.position(), 5000);
        b.write(cod::MODES_OF_OPERATION, 0, &[6]).unwrap();
        // Not started: target reached (bit 10), not attained.
        assert_eq!(b.read(cod::STATUSWORD, 0), Ok(0x0437));
        b.hear(rpdo1(NODE, CW_ENABLE_OPERATION | cod::CW_HOMING_START, 0));
        assert_eq!(b.read(cod::STATUSWORD, 0), Ok(0x1437), "attained and reached");
        for _ in 0..20 {
            b.tick(DT);
        }
        assert_eq!((b.d.position(), b.d.encoder(), b.d.home()), (0, 5000, 5000), "home; the motor did not move");
        assert_eq!(b.read(cod::POSITION_ACTUAL, 0), Ok(0));
        // Back to CSP while enabled: from the actual position, nothing moves.
        b.write(cod::MODES_OF_OPERATION, 0, &[8]).unwrap();
        assert_eq!((b.d.target(), b.read(cod::STATUSWORD, 0)), (0, Ok(0x0037)));
        b.hear(rpdo1(NODE, CW_ENABLE_OPERATION, 300));
        for _ in 0..200 {
            b.tick(DT);
        }
        assert_eq!((b.d.position(), b.d.encoder()), (300, 5300));
        // In mode 6 bit 13 is no following error (a target far away is not followed).
        b.write(cod::MODES_OF_OPERATION, 0, &[6]).unwrap();
        b.hear(rpdo1(NODE, CW_ENABLE_OPERATION, 90_000));
        assert!(b.tick(DT).iter().all(|f| emcy_code(f).is_none()));
        assert_eq!(b.read(cod::STATUSWORD, 0).unwrap() & 0x2000, 0);
    }

    #[test]
    fn injected_faults() {
        // reboot: boot-up again, switch on disabled, the encoder kept.
        let mut b = Bench::enabled();
        b.d.inject(Fault::Reboot);
        assert_eq!(b.tick(DT), [cia402::heartbeat(NODE, NmtState::BootUp)]);
        assert_eq!((b.d.state(), b.d.position()), (DriveState::SwitchOnDisabled, 1000));
        // nmt_preop: heartbeats 0x7F, PDOs stop.
        let mut b = Bench::enabled();
        b.d.inject(Fault::NmtPreOperational);
        assert!(b.hear(sync()).is_empty());
        let beats: Vec<u8> = (0..100).flat_map(|_| b.tick(DT)).filter(|f| f.id == 0x705).map(|f| f.data[0]).collect();
        assert_eq!(beats, [0x7F]);
        // sdo_abort: every access to the index, any sub-index, aborted with 0x08000020.
        b.d.inject(Fault::SdoAbort(0x60C2));
        assert_eq!(b.read(0x60C2, 1), Err(0x0800_0020));
        assert_eq!(b.write(0x60C2, 2, &[0xFD]), Err(0x0800_0020));
        assert_eq!(b.read(0x60C2, 9), Err(0x0800_0020));
        assert_eq!(b.read(0x6098, 0), Ok(37));
        b.d.clear_fault();
        assert_eq!(b.read(0x60C2, 1), Ok(1));
        // busoff: nothing sent, nothing heard, for good.
        let mut b = Bench::enabled();
        b.d.inject(Fault::BusOff);
        b.d.clear_fault();
        assert!(b.hear(cia402::sdo_upload_request(NODE, 0x1000, 0)).is_empty());
        assert!(b.hear(sync()).is_empty());
        assert!((0..300).flat_map(|_| b.tick(DT)).next().is_none());
        b.hear(cia402::nmt(NmtCommand::ResetNode, NODE));
        assert!(b.tick(DT).is_empty(), "no boot-up either");
        // emcy: sent and entered; cleared alone, the other faults stay.
        let mut b = Bench::enabled();
        b.d.inject(Fault::SdoAbort(0x1000));
        b.d.inject(Fault::Emcy(0x2310));
        assert_eq!(b.tick(DT).iter().filter_map(emcy_code).collect::<Vec<_>>(), [0x2310]);
        b.d.clear_emcy();
        assert_eq!(b.d.injected(), Injected { sdo_abort: Some(0x1000), ..Injected::default() });
    }
}
