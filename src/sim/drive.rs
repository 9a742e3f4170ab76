//! A simulated CiA 402 drive in cyclic synchronous position (CSP) mode: plain state driven
//! by the frames it receives ([`DriveSim::on_frame`]) and by simulated time
//! ([`DriveSim::tick`]); it emits its frames through a callback. No clock, no I/O, no
//! allocation: the caller says what time it is, so tests are exact.
//!
//! Model: NMT (boot-up, pre-operational, operational, stopped, resets); SDO objects 0x6040,
//! 0x6041, 0x6060 (only 8 = CSP accepted), 0x6061, 0x6064; the CiA 402 power state
//! machine; TPDO1 on every SYNC while operational; in operation enabled the position
//! follows the latest RPDO1 target with limited speed and acceleration, and a following
//! error beyond the limit trips a fault (EMCY 0x8611, statusword bit 13). The fault reaction
//! is instantaneous (the motor stops; fault reaction active is never reported). A quick
//! stop decelerates at the acceleration limit and holds in quick stop active.

use crate::can::CanFrame;
use crate::can::cia402::{self, ControlCommand, DriveState, Emcy, Message, NmtCommand, NmtState, SdoRequest, SdoValue};
use crate::config::DriveConfig;

/// SDO abort 0x06070010: data type does not match, length of service parameter does not match.
pub const ABORT_TYPE_LENGTH: u32 = 0x0607_0010;

/// A fault to inject into a simulated drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Fault {
    /// The drive falls silent: sends nothing (no heartbeat, TPDO, SDO answer) and ignores every frame.
    Silent,
    /// The drive sends EMCY with this error code and enters fault; a fault reset is refused until cleared.
    Emcy(u16),
    /// The motor stalls, so the following error trips once the target moves beyond the limit.
    FollowingError,
}

/// The limits of one simulated drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveLimits {
    /// Heartbeat period \[s\].
    pub heartbeat_s: f64,
    /// Following error limit \[counts\].
    pub following_error_limit: u32,
    /// Speed limit [counts/s].
    pub max_velocity: f64,
    /// Acceleration limit [counts/s^2].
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

/// NMT state of the simulated node, including the initialising state before boot-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Nmt {
    Initialising,
    PreOperational,
    Operational,
    Stopped,
}

/// One simulated CiA 402 drive in CSP mode; see the module documentation for the model.
#[derive(Debug, Clone)]
pub struct DriveSim {
    node: u8,
    limits: DriveLimits,
    nmt: Nmt,
    state: DriveState,
    mode: i8,
    controlword: u16,
    target: i32,
    pos: f64,
    vel: f64,
    following_error: bool,
    fault: Option<Fault>,
    pending_emcy: Option<u16>,
    next_heartbeat_s: f64,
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
            following_error: false,
            fault: None,
            pending_emcy: None,
            next_heartbeat_s: 0.0,
        }
    }

    /// The same drive starting at `counts` \[counts\] (its encoder position at power-up).
    pub fn with_position(mut self, counts: i32) -> Self {
        self.pos = f64::from(counts);
        self.target = counts;
        self
    }

    /// CANopen node id.
    pub fn node(&self) -> u8 {
        self.node
    }

    /// Position actual, 0x6064 \[counts\].
    pub fn position(&self) -> i32 {
        self.pos.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }

    /// Actual velocity [counts/s].
    pub fn velocity(&self) -> f64 {
        self.vel
    }

    /// The target the drive follows in operation enabled \[counts\].
    pub fn target(&self) -> i32 {
        self.target
    }

    /// CiA 402 power state.
    pub fn state(&self) -> DriveState {
        self.state
    }

    /// Mode of operation, 0x6060 (8 = CSP once set).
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

    /// The injected fault, if any.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// Statusword, 0x6041: state bits, voltage enabled (0x0010), following error (0x2000).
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
        if self.following_error {
            sw |= cia402::SW_FOLLOWING_ERROR;
        }
        sw
    }

    /// Inject a fault; an EMCY fault is sent and entered on the next tick.
    pub fn inject(&mut self, fault: Fault) {
        self.fault = Some(fault);
        self.pending_emcy = match fault {
            Fault::Emcy(code) => Some(code),
            _ => None,
        };
    }

    /// Remove the injected fault (a drive in fault still needs a fault reset).
    pub fn clear_fault(&mut self) {
        self.fault = None;
        self.pending_emcy = None;
    }

    fn silent(&self) -> bool {
        self.fault == Some(Fault::Silent)
    }

    /// React to one received frame at time `_now_s` \[s\]; answers go to `out`.
    pub fn on_frame(&mut self, f: &CanFrame, _now_s: f64, out: &mut impl FnMut(CanFrame)) {
        if self.silent() || self.nmt == Nmt::Initialising {
            return;
        }
        let Ok(msg) = cia402::decode(f) else { return };
        match msg {
            Message::Nmt { command, node } if node == 0 || node == self.node => self.on_nmt(command),
            Message::Sync { .. } if self.nmt == Nmt::Operational => {
                out(cia402::tpdo1(self.node, self.statusword(), self.position()));
            }
            Message::Rpdo1 { node, controlword, target } if node == self.node && self.nmt == Nmt::Operational => {
                self.on_controlword(controlword, out);
                if self.state == DriveState::OperationEnabled {
                    self.target = target;
                }
            }
            Message::SdoRequest { node, request } if node == self.node && self.nmt != Nmt::Stopped => {
                self.on_sdo(request, out);
            }
            _ => {}
        }
    }

    fn on_nmt(&mut self, command: NmtCommand) {
        match command {
            NmtCommand::Start => self.nmt = Nmt::Operational,
            NmtCommand::Stop => self.nmt = Nmt::Stopped,
            NmtCommand::EnterPreOperational => self.nmt = Nmt::PreOperational,
            NmtCommand::ResetCommunication => self.nmt = Nmt::Initialising,
            NmtCommand::ResetNode => {
                let p = self.position();
                let fault = self.fault;
                *self = DriveSim::new(self.node, self.limits).with_position(p);
                self.fault = fault;
            }
        }
    }

    fn on_controlword(&mut self, cw: u16, out: &mut impl FnMut(CanFrame)) {
        use DriveState::*;
        let prev = self.controlword;
        self.controlword = cw;
        if matches!(self.state, Fault | FaultReactionActive) {
            let rising = cw & cia402::CW_FAULT_RESET != 0 && prev & cia402::CW_FAULT_RESET == 0;
            if rising && !matches!(self.fault, Some(self::Fault::Emcy(_))) {
                self.state = SwitchOnDisabled;
                self.following_error = false;
                self.send_emcy(cia402::EMCY_NO_ERROR, 0x00, out);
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
    }

    fn on_sdo(&mut self, req: SdoRequest, out: &mut impl FnMut(CanFrame)) {
        let node = self.node;
        match req {
            SdoRequest::Download { index, sub, data, size } => {
                let known = matches!(
                    index,
                    cia402::OD_CONTROLWORD
                        | cia402::OD_STATUSWORD
                        | cia402::OD_MODES_OF_OPERATION
                        | cia402::OD_MODES_DISPLAY
                        | cia402::OD_POSITION_ACTUAL
                );
                let reply = if !known {
                    cia402::sdo_abort(node, index, sub, cia402::ABORT_NO_OBJECT)
                } else if sub != 0 {
                    cia402::sdo_abort(node, index, sub, cia402::ABORT_NO_SUBINDEX)
                } else {
                    match index {
                        cia402::OD_MODES_OF_OPERATION if size != 1 => {
                            cia402::sdo_abort(node, index, sub, ABORT_TYPE_LENGTH)
                        }
                        cia402::OD_MODES_OF_OPERATION if data[0] as i8 == cia402::MODE_CSP => {
                            self.mode = cia402::MODE_CSP;
                            cia402::sdo_download_ack(node, index, sub)
                        }
                        cia402::OD_MODES_OF_OPERATION => cia402::sdo_abort(node, index, sub, cia402::ABORT_VALUE_RANGE),
                        cia402::OD_CONTROLWORD if size != 2 => cia402::sdo_abort(node, index, sub, ABORT_TYPE_LENGTH),
                        cia402::OD_CONTROLWORD => {
                            self.on_controlword(u16::from_le_bytes([data[0], data[1]]), out);
                            cia402::sdo_download_ack(node, index, sub)
                        }
                        _ => cia402::sdo_abort(node, index, sub, cia402::ABORT_READ_ONLY),
                    }
                };
                out(reply);
            }
            SdoRequest::Upload { index, sub } => {
                let value = match index {
                    cia402::OD_MODES_OF_OPERATION | cia402::OD_MODES_DISPLAY => Some(SdoValue::I8(self.mode)),
                    cia402::OD_STATUSWORD => Some(SdoValue::U16(self.statusword())),
                    cia402::OD_CONTROLWORD => Some(SdoValue::U16(self.controlword)),
                    cia402::OD_POSITION_ACTUAL => Some(SdoValue::I32(self.position())),
                    _ => None,
                };
                out(match value {
                    None => cia402::sdo_abort(node, index, sub, cia402::ABORT_NO_OBJECT),
                    Some(_) if sub != 0 => cia402::sdo_abort(node, index, sub, cia402::ABORT_NO_SUBINDEX),
                    Some(v) => cia402::sdo_upload_response(node, index, sub, v),
                });
            }
            SdoRequest::Abort { .. } => {}
        }
    }

    fn send_emcy(&self, code: u16, register: u8, out: &mut impl FnMut(CanFrame)) {
        if matches!(self.nmt, Nmt::PreOperational | Nmt::Operational) && !self.silent() {
            out(cia402::emcy(self.node, &Emcy { code, register, manufacturer: [0; 5] }));
        }
    }

    fn enter_fault(&mut self, code: u16, out: &mut impl FnMut(CanFrame)) {
        self.state = DriveState::Fault;
        self.vel = 0.0;
        // Error register 0x1001 bit 0: generic error.
        self.send_emcy(code, 0x01, out);
    }

    /// Advance simulated time to `now_s` \[s\] by `dt` \[s\]: boot, motion, following error, heartbeat.
    pub fn tick(&mut self, now_s: f64, dt: f64, out: &mut impl FnMut(CanFrame)) {
        if self.nmt == Nmt::Initialising {
            if self.silent() {
                return;
            }
            out(cia402::heartbeat(self.node, NmtState::BootUp));
            self.nmt = Nmt::PreOperational;
            self.next_heartbeat_s = now_s + self.limits.heartbeat_s;
        }
        if let Some(code) = self.pending_emcy.take() {
            self.enter_fault(code, out);
        }
        if dt.is_finite() && dt > 0.0 {
            self.integrate(dt);
        }
        if self.state == DriveState::OperationEnabled {
            let e = (i64::from(self.target) - i64::from(self.position())).unsigned_abs();
            if e > u64::from(self.limits.following_error_limit) {
                self.following_error = true;
                self.enter_fault(cia402::EMCY_FOLLOWING_ERROR, out);
            }
        }
        if now_s >= self.next_heartbeat_s {
            if let (false, Some(state)) = (self.silent(), self.nmt_state()) {
                out(cia402::heartbeat(self.node, state));
            }
            self.next_heartbeat_s += self.limits.heartbeat_s;
            if self.next_heartbeat_s <= now_s {
                self.next_heartbeat_s = now_s + self.limits.heartbeat_s;
            }
        }
    }

    /// Move the motor for `dt` [s]: toward the target in CSP, braking in quick stop, else held.
    fn integrate(&mut self, dt: f64) {
        let stalled = self.fault == Some(Fault::FollowingError);
        let goal = match self.state {
            DriveState::OperationEnabled if self.mode == cia402::MODE_CSP && !stalled => Some(f64::from(self.target)),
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
}
