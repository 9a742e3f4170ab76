//! The bring-up of one CANopen drive, every step by SDO ([`DriveBringUp`]): a pure state
//! machine fed with frames and the time, run on the real-time thread before the drives are
//! started, one drive's steps after another's answers, all drives side by side.
//!
//! The steps, in this order (each SDO with `drive.sdo_timeout_ms`):
//! 1. NMT reset communication, then the boot-up (0x700 + node, `[0x00]`) within
//!    `drive.boot_timeout_ms`;
//! 2. read 0x1000 (its low 16 bits must be 0x0192, CiA 402), 0x1018:1-4 (vendor id, product
//!    code, revision, serial; the first two checked against `drive.vendor_id` /
//!    `drive.product_code` when set) and 0x1008, the device name (a segmented upload);
//! 3. map RPDO1 (0x1400 / 0x1600) = controlword + target position and TPDO1 (0x1800 /
//!    0x1A00) = statusword + position actual, transmission type 1: the COB-ID with bit 31
//!    set (off), the transmission type, the count 0, the entries, the count, the COB-ID
//!    without bit 31;
//! 4. 0x60C2 = the control period, 0x1017 = `drive.heartbeat_ms`, 0x1016:1 = the master's
//!    node id << 16 | 3 heartbeat periods (the drive stops when the master falls silent);
//! 5. with `drive.homing = "cia402"`, homing mode 6, all by SDO: 0x6098 =
//!    `drive.homing_method`, 0x6060 = 6 confirmed on 0x6061, controlword 0x06 -> 0x07 ->
//!    0x0F, then 0x1F (bit 4 rising: start), 0x6041 read until bit 12 (homing attained)
//!    with bit 10 (target reached), bit 13 (homing error) or `drive.homing_timeout_ms`
//!    refusing the drive, then controlword 0x06 (ready to switch on) before CSP;
//! 6. 0x6060 = 8 (CSP), confirmed by reading 0x6061; then the statusword 0x6041 and the
//!    position actual 0x6064, where the targets start, so nothing moves at enable.
//!
//! A step aborted or timed out ends the bring-up with [`Failure`], which names the object
//! and the abort; the caller raises `enable_failed` with it. No allocation, no clock.

use crate::can::CanFrame;
use crate::can::cia402::{self, HEARTBEAT_BASE, NmtCommand, SDO_TX_BASE};
use crate::can::od;
use crate::can::sdo::{SdoAbort, Step, Transfer};
use crate::config::{Config, Homing};

/// Longest device name kept \[bytes\] (the rest is cut).
pub const NAME_BYTES: usize = 64;
/// Reads of 0x6061 that may still show another mode before the drive is refused.
pub const MODE_READS: u8 = 10;

/// What the bring-up writes and checks, from the configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    /// 0x60C2: (value, exponent) of the control period.
    pub period: (u8, i8),
    /// 0x1017 \[ms\].
    pub heartbeat_ms: u16,
    /// 0x1016:1: master node << 16 | consumer time \[ms\].
    pub consumer: u32,
    /// Each SDO's answer within this \[ns\].
    pub sdo_timeout_ns: u64,
    /// The boot-up within this \[ns\].
    pub boot_timeout_ns: u64,
    /// 0x1018:1 must be this, when set.
    pub vendor_id: Option<u32>,
    /// 0x1018:2 must be this, when set.
    pub product_code: Option<u32>,
    /// 0x6098 = this before CSP, with CiA 402 homing.
    pub homing_method: Option<i8>,
    /// CiA 402 homing within this \[ns\].
    pub homing_timeout_ns: u64,
}

impl Plan {
    /// The plan of `cfg` (validated: the rate gives a 0x60C2 period, or the nearest in
    /// microseconds).
    pub fn of(cfg: &Config) -> Plan {
        Plan::with(cfg, &cfg.drive)
    }

    /// The plan of tendon `i`'s drive: [`Plan::of`] with its overrides (identity, homing).
    pub fn for_drive(cfg: &Config, i: usize) -> Plan {
        Plan::with(cfg, &cfg.drive_params(i))
    }

    fn with(cfg: &Config, d: &crate::config::DriveConfig) -> Plan {
        let period_us = (1_000_000 / cfg.controller.rate_hz.max(1)).max(1);
        let period = od::interpolation_period(period_us).unwrap_or((period_us.min(255) as u8, -6));
        let consumer_ms = (3 * u64::from(d.heartbeat_ms)).min(0xFFFF) as u32;
        Plan {
            period,
            heartbeat_ms: d.heartbeat_ms.min(0xFFFF) as u16,
            consumer: u32::from(cfg.can.master_node_id) << 16 | consumer_ms,
            sdo_timeout_ns: u64::from(d.sdo_timeout_ms) * 1_000_000,
            boot_timeout_ns: u64::from(d.boot_timeout_ms) * 1_000_000,
            vendor_id: d.vendor_id,
            product_code: d.product_code,
            homing_method: (d.homing == Homing::Cia402).then_some(d.homing_method),
            homing_timeout_ns: u64::from(d.homing_timeout_ms) * 1_000_000,
        }
    }
}

/// Why a drive was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Failure {
    /// An SDO step was aborted (by the drive, or by the master: a timeout, a protocol error).
    Abort {
        /// Whether the object was read (else written).
        read: bool,
        /// The abort, with its object.
        abort: SdoAbort,
    },
    /// No boot-up within `drive.boot_timeout_ms` after NMT reset communication.
    NoBootUp {
        /// The timeout \[ms\].
        ms: u32,
    },
    /// 0x1000's profile is not 0x0192.
    NotCia402 {
        /// 0x1000 as read.
        device_type: u32,
    },
    /// 0x1018:`sub` is not what the configuration wants.
    Identity {
        /// 1 vendor id, 2 product code.
        sub: u8,
        /// As read.
        got: u32,
        /// As configured.
        want: u32,
    },
    /// CiA 402 homing reported an error (statusword bit 13).
    HomingError {
        /// The statusword.
        statusword: u16,
    },
    /// CiA 402 homing did not finish within `drive.homing_timeout_ms`.
    HomingTimeout {
        /// The timeout \[ms\].
        ms: u32,
        /// The last statusword.
        statusword: u16,
    },
    /// 0x6061 did not show the mode written to 0x6060.
    Mode {
        /// The mode written.
        want: i8,
        /// The mode 0x6061 showed last.
        got: i8,
    },
}

impl Failure {
    /// The object concerned, as (index, sub) (NMT: 0x0000).
    pub fn object(&self) -> (u16, u8) {
        match *self {
            Failure::Abort { abort, .. } => (abort.index, abort.sub),
            Failure::NoBootUp { .. } => (0, 0),
            Failure::NotCia402 { .. } => (od::DEVICE_TYPE, 0),
            Failure::Identity { sub, .. } => (od::IDENTITY, sub),
            Failure::Mode { .. } => (od::MODES_DISPLAY, 0),
            Failure::HomingError { .. } | Failure::HomingTimeout { .. } => (od::STATUSWORD, 0),
        }
    }

    /// The code telemetry carries: the abort code, the value read, or 0.
    pub fn code(&self) -> u32 {
        match *self {
            Failure::Abort { abort, .. } => abort.code,
            Failure::NoBootUp { .. } => 0,
            Failure::NotCia402 { device_type } => device_type,
            Failure::Identity { got, .. } => got,
            Failure::Mode { got, .. } => got as u8 as u32,
            Failure::HomingError { statusword } | Failure::HomingTimeout { statusword, .. } => u32::from(statusword),
        }
    }
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Failure::Abort { read, abort } => write!(
                f,
                "SDO {} of {:#06X}:{} ({}) aborted: {} ({:#010X})",
                if read { "read" } else { "write" },
                abort.index,
                abort.sub,
                od::object_name(abort.index),
                crate::can::sdo::abort_name(abort.code),
                abort.code
            ),
            Failure::NoBootUp { ms } => write!(f, "no boot-up within {ms} ms of NMT reset communication"),
            Failure::NotCia402 { device_type } => {
                write!(f, "0x1000 (device type) is {device_type:#010X}: not a CiA 402 drive (low 16 bits 0x0192)")
            }
            Failure::Identity { sub, got, want } => write!(
                f,
                "0x1018:{sub} ({}) is {got:#010X}, the configuration wants {want:#010X}",
                if sub == 1 { "vendor id" } else { "product code" }
            ),
            Failure::HomingError { statusword } => {
                write!(f, "homing (mode 6) failed: statusword {statusword:#06X} has bit 13, homing error")
            }
            Failure::HomingTimeout { ms, statusword } => write!(
                f,
                "homing (mode 6) not attained within {ms} ms (statusword {statusword:#06X}, bits 12 and 10 wanted)"
            ),
            Failure::Mode { want, got } => {
                write!(f, "0x6061 (modes of operation display) shows {got} after 0x6060 = {want}")
            }
        }
    }
}

/// What a drive told about itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Identity {
    /// 0x1000.
    pub device_type: u32,
    /// 0x1018:1.
    pub vendor_id: u32,
    /// 0x1018:2.
    pub product_code: u32,
    /// 0x1018:3.
    pub revision: u32,
    /// 0x1018:4.
    pub serial: u32,
    /// 0x1008, cut at [`NAME_BYTES`].
    name: [u8; NAME_BYTES],
    name_len: u8,
}

impl Default for Identity {
    fn default() -> Self {
        Identity {
            device_type: 0,
            vendor_id: 0,
            product_code: 0,
            revision: 0,
            serial: 0,
            name: [0; NAME_BYTES],
            name_len: 0,
        }
    }
}

impl Identity {
    /// The device name, its bytes that are not UTF-8 replaced.
    pub fn name(&self) -> String {
        String::from_utf8_lossy(&self.name[..usize::from(self.name_len)]).trim_end_matches('\0').to_string()
    }

    /// As `GET /api/drives` and a recording's `drive` event give it.
    pub fn wire(&self) -> crate::wire::DriveIdentity {
        crate::wire::DriveIdentity {
            device_type: self.device_type,
            vendor_id: self.vendor_id,
            product_code: self.product_code,
            revision: self.revision,
            serial: self.serial,
            name: self.name(),
        }
    }
}

/// Where a bring-up stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Not begun.
    Idle,
    /// Under way.
    Working,
    /// Every step done.
    Done,
    /// Refused.
    Failed(Failure),
}

/// One step: NMT reset and boot-up, a read, or a write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Action {
    Reset,
    Read(u16, u8),
    Write(u16, u8, [u8; 4], u8),
    /// Read 0x6041 until homing is attained.
    PollHoming,
}

fn w8(index: u16, sub: u8, v: u8) -> Action {
    Action::Write(index, sub, [v, 0, 0, 0], 1)
}

fn w16(index: u16, sub: u8, v: u16) -> Action {
    let b = v.to_le_bytes();
    Action::Write(index, sub, [b[0], b[1], 0, 0], 2)
}

fn w32(index: u16, sub: u8, v: u32) -> Action {
    Action::Write(index, sub, v.to_le_bytes(), 4)
}

/// Step `k` of the bring-up of `node` under `plan`; `None` past the last.
fn action(k: usize, node: u8, plan: &Plan) -> Option<Action> {
    let rx = u32::from(cia402::RPDO1_BASE) + u32::from(node);
    let tx = u32::from(cia402::TPDO1_BASE) + u32::from(node);
    let [r1, r2] = od::RPDO1_ENTRIES;
    let [t1, t2] = od::TPDO1_ENTRIES;
    let common = [
        Action::Reset,
        Action::Read(od::DEVICE_TYPE, 0),
        Action::Read(od::IDENTITY, 1),
        Action::Read(od::IDENTITY, 2),
        Action::Read(od::IDENTITY, 3),
        Action::Read(od::IDENTITY, 4),
        Action::Read(od::DEVICE_NAME, 0),
        w32(od::RPDO1_COMM, 1, od::PDO_OFF | rx),
        w8(od::RPDO1_COMM, 2, od::TRANSMISSION_EVERY_SYNC),
        w8(od::RPDO1_MAP, 0, 0),
        w32(od::RPDO1_MAP, 1, r1),
        w32(od::RPDO1_MAP, 2, r2),
        w8(od::RPDO1_MAP, 0, 2),
        w32(od::RPDO1_COMM, 1, rx),
        w32(od::TPDO1_COMM, 1, od::PDO_OFF | tx),
        w8(od::TPDO1_COMM, 2, od::TRANSMISSION_EVERY_SYNC),
        w8(od::TPDO1_MAP, 0, 0),
        w32(od::TPDO1_MAP, 1, t1),
        w32(od::TPDO1_MAP, 2, t2),
        w8(od::TPDO1_MAP, 0, 2),
        w32(od::TPDO1_COMM, 1, tx),
        w8(od::INTERPOLATION_PERIOD, 1, plan.period.0),
        w8(od::INTERPOLATION_PERIOD, 2, plan.period.1 as u8),
        w16(od::HEARTBEAT_PRODUCER, 0, plan.heartbeat_ms),
        w32(od::HEARTBEAT_CONSUMER, 1, plan.consumer),
    ];
    let tail = [
        w8(od::MODES_OF_OPERATION, 0, cia402::MODE_CSP as u8),
        Action::Read(od::MODES_DISPLAY, 0),
        Action::Read(od::STATUSWORD, 0),
        Action::Read(od::POSITION_ACTUAL, 0),
    ];
    if k < common.len() {
        return Some(common[k]);
    }
    let mut k = k - common.len();
    if let Some(m) = plan.homing_method {
        let homing = [
            w8(od::HOMING_METHOD, 0, m as u8),
            w8(od::MODES_OF_OPERATION, 0, od::MODE_HOMING as u8),
            Action::Read(od::MODES_DISPLAY, 0),
            w16(od::CONTROLWORD, 0, cia402::CW_SHUTDOWN),
            w16(od::CONTROLWORD, 0, cia402::CW_SWITCH_ON),
            w16(od::CONTROLWORD, 0, cia402::CW_ENABLE_OPERATION),
            w16(od::CONTROLWORD, 0, cia402::CW_ENABLE_OPERATION | od::CW_HOMING_START),
            Action::PollHoming,
            w16(od::CONTROLWORD, 0, cia402::CW_SHUTDOWN),
        ];
        if k < homing.len() {
            return Some(homing[k]);
        }
        k -= homing.len();
    }
    tail.get(k).copied()
}

/// The bring-up of one drive; see the module documentation.
#[derive(Clone, Copy, Debug)]
pub struct DriveBringUp {
    node: u8,
    k: usize,
    transfer: Option<Transfer>,
    deadline_ns: u64,
    mode_reads: u8,
    /// The mode last written to 0x6060, which 0x6061 must show.
    mode_written: i8,
    /// CiA 402 homing must be attained by then \[ns\].
    homing_deadline_ns: u64,
    outcome: Outcome,
    /// What the drive reported.
    pub identity: Identity,
    /// 0x6041 at the end \[statusword\].
    pub statusword: u16,
    /// 0x6064 at the end \[counts\].
    pub position: i32,
}

impl DriveBringUp {
    /// Not begun, for drive `node`.
    pub fn new(node: u8) -> DriveBringUp {
        DriveBringUp {
            node,
            k: 0,
            transfer: None,
            deadline_ns: 0,
            mode_reads: 0,
            mode_written: 0,
            homing_deadline_ns: 0,
            outcome: Outcome::Idle,
            identity: Identity::default(),
            statusword: 0,
            position: 0,
        }
    }

    /// The drive's node id.
    pub fn node(&self) -> u8 {
        self.node
    }

    /// Where it stands.
    pub fn outcome(&self) -> Outcome {
        self.outcome
    }

    /// The step under way (0: NMT reset and boot-up), for the console.
    pub fn step(&self) -> usize {
        self.k
    }

    /// Begin (again) at `now_ns`: NMT reset communication goes to `send`.
    pub fn start(&mut self, plan: &Plan, now_ns: u64, send: &mut impl FnMut(CanFrame)) {
        *self = DriveBringUp::new(self.node);
        self.outcome = Outcome::Working;
        self.begin(plan, now_ns, send);
    }

    fn begin(&mut self, plan: &Plan, now_ns: u64, send: &mut impl FnMut(CanFrame)) {
        match action(self.k, self.node, plan) {
            None => {
                self.transfer = None;
                self.outcome = Outcome::Done;
            }
            Some(Action::Reset) => {
                self.transfer = None;
                self.deadline_ns = now_ns.saturating_add(plan.boot_timeout_ns);
                send(cia402::nmt(NmtCommand::ResetCommunication, self.node));
            }
            Some(a @ (Action::Read(..) | Action::PollHoming)) => {
                let (index, sub) = if let Action::Read(i, s) = a { (i, s) } else { (od::STATUSWORD, 0) };
                let (t, f) = Transfer::upload(self.node, index, sub);
                self.transfer = Some(t);
                self.deadline_ns = now_ns.saturating_add(plan.sdo_timeout_ns);
                send(f);
            }
            Some(Action::Write(index, sub, data, len)) => {
                if index == od::MODES_OF_OPERATION {
                    self.mode_written = data[0] as i8;
                    self.mode_reads = 0;
                }
                if (index, data[0]) == (od::CONTROLWORD, (cia402::CW_ENABLE_OPERATION | od::CW_HOMING_START) as u8) {
                    self.homing_deadline_ns = now_ns.saturating_add(plan.homing_timeout_ns);
                }
                let Some((t, f)) = Transfer::download(self.node, index, sub, &data[..usize::from(len)]) else {
                    unreachable!("a write of 1 to 4 bytes");
                };
                self.transfer = Some(t);
                self.deadline_ns = now_ns.saturating_add(plan.sdo_timeout_ns);
                send(f);
            }
        }
    }

    fn fail(&mut self, why: Failure) {
        self.transfer = None;
        self.outcome = Outcome::Failed(why);
    }

    /// One frame from the bus at `now_ns`: a boot-up or an SDO answer of this drive moves
    /// the bring-up on; anything else is ignored.
    pub fn on_frame(&mut self, f: &CanFrame, plan: &Plan, now_ns: u64, send: &mut impl FnMut(CanFrame)) {
        if self.outcome != Outcome::Working {
            return;
        }
        let node = u16::from(self.node);
        match self.transfer.as_mut() {
            None if f.id == HEARTBEAT_BASE + node && f.payload() == [0x00] && !f.rtr => {
                self.k += 1;
                self.begin(plan, now_ns, send);
            }
            Some(t) if f.id == SDO_TX_BASE + node => match t.on_frame(f) {
                Step::Ignored => {}
                Step::Send(reply) => {
                    self.deadline_ns = now_ns.saturating_add(plan.sdo_timeout_ns);
                    send(reply);
                }
                Step::Failed(abort, reply) => {
                    if let Some(r) = reply {
                        send(r);
                    }
                    let read = matches!(action(self.k, self.node, plan), Some(Action::Read(..) | Action::PollHoming));
                    self.fail(Failure::Abort { read, abort });
                }
                Step::Done => {
                    let t = *t;
                    self.done(&t, plan, now_ns, send);
                }
            },
            _ => {}
        }
    }

    /// A step finished: check what it read, then the next.
    fn done(&mut self, t: &Transfer, plan: &Plan, now_ns: u64, send: &mut impl FnMut(CanFrame)) {
        let v = t.data().as_u32();
        if action(self.k, self.node, plan) == Some(Action::PollHoming) {
            let sw = v as u16;
            if sw & od::SW_HOMING_ERROR != 0 {
                return self.fail(Failure::HomingError { statusword: sw });
            }
            let attained = od::SW_HOMING_ATTAINED | od::SW_TARGET_REACHED;
            if sw & attained != attained {
                if now_ns > self.homing_deadline_ns {
                    let ms = (plan.homing_timeout_ns / 1_000_000) as u32;
                    return self.fail(Failure::HomingTimeout { ms, statusword: sw });
                }
                // Not yet: read again.
                return self.begin(plan, now_ns, send);
            }
            self.k += 1;
            return self.begin(plan, now_ns, send);
        }
        let id = &mut self.identity;
        match t.object() {
            (od::DEVICE_TYPE, 0) => {
                id.device_type = v;
                if v & 0xFFFF != od::PROFILE_CIA402 {
                    return self.fail(Failure::NotCia402 { device_type: v });
                }
            }
            (od::IDENTITY, 1) => {
                id.vendor_id = v;
                if let Some(want) = plan.vendor_id.filter(|&w| w != v) {
                    return self.fail(Failure::Identity { sub: 1, got: v, want });
                }
            }
            (od::IDENTITY, 2) => {
                id.product_code = v;
                if let Some(want) = plan.product_code.filter(|&w| w != v) {
                    return self.fail(Failure::Identity { sub: 2, got: v, want });
                }
            }
            (od::IDENTITY, 3) => id.revision = v,
            (od::IDENTITY, 4) => id.serial = v,
            (od::DEVICE_NAME, 0) => {
                let b = t.data().as_slice();
                let n = b.len().min(NAME_BYTES);
                id.name[..n].copy_from_slice(&b[..n]);
                id.name_len = n as u8;
            }
            (od::MODES_DISPLAY, 0) => {
                let got = v as u8 as i8;
                if got != self.mode_written {
                    self.mode_reads += 1;
                    if self.mode_reads >= MODE_READS {
                        return self.fail(Failure::Mode { want: self.mode_written, got });
                    }
                    // Read again: a drive may take a few cycles to switch modes.
                    return self.begin(plan, now_ns, send);
                }
            }
            (od::STATUSWORD, 0) => self.statusword = v as u16,
            (od::POSITION_ACTUAL, 0) => self.position = v as i32,
            _ => {}
        }
        self.k += 1;
        self.begin(plan, now_ns, send);
    }

    /// The time is `now_ns`: a boot-up or an answer overdue ends the bring-up (an SDO
    /// timeout is aborted to the drive too).
    pub fn poll(&mut self, plan: &Plan, now_ns: u64, send: &mut impl FnMut(CanFrame)) {
        if self.outcome != Outcome::Working || now_ns <= self.deadline_ns {
            return;
        }
        match self.transfer.as_mut() {
            None => {
                let ms = (plan.boot_timeout_ns / 1_000_000) as u32;
                self.fail(Failure::NoBootUp { ms });
            }
            Some(t) => {
                let (abort, f) = t.timed_out();
                send(f);
                let read = matches!(action(self.k, self.node, plan), Some(Action::Read(..) | Action::PollHoming));
                self.fail(Failure::Abort { read, abort });
            }
        }
    }
}

/// What `GET /api/drives` shows of one drive: its bring-up and what the bus last said.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveReport {
    /// Node id.
    pub node: u8,
    /// Where its bring-up stands.
    pub outcome: Outcome,
    /// The bring-up step under way or last done.
    pub step: u16,
    /// What it reported of itself.
    pub identity: Identity,
    /// The NMT state of its latest heartbeat, if one came.
    pub nmt: Option<crate::can::NmtState>,
    /// The homing offset in force \[counts\].
    pub homing_offset: i32,
    /// The position actual read at bring-up \[counts\].
    pub position_at_bring_up: i32,
}

/// Every drive's [`DriveReport`], tendon order (the first `n`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DrivesReport {
    /// Number of drives.
    pub n: usize,
    /// The reports.
    pub drives: [DriveReport; crate::model::N_MAX],
}

impl Default for DrivesReport {
    fn default() -> Self {
        let none = DriveReport {
            node: 0,
            outcome: Outcome::Idle,
            step: 0,
            identity: Identity::default(),
            nmt: None,
            homing_offset: 0,
            position_at_bring_up: 0,
        };
        DrivesReport { n: 0, drives: [none; crate::model::N_MAX] }
    }
}

impl DrivesReport {
    /// The reports of the drives.
    pub fn as_slice(&self) -> &[DriveReport] {
        &self.drives[..self.n]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::cia402::{NmtState, heartbeat, sdo_abort};

    fn plan() -> Plan {
        Plan::of(&Config::default_config())
    }

    /// A tiny server that acknowledges every write and answers reads from `read`.
    fn answer(req: &CanFrame, read: &dyn Fn(u16, u8) -> Option<Vec<u8>>, seg: &mut Vec<u8>) -> Option<CanFrame> {
        let b = req.payload();
        let node = (req.id - 0x600) as u8;
        let (index, sub) = (u16::from_le_bytes([b[1], b[2]]), b[3]);
        let reply = |d: [u8; 8]| CanFrame::fixed(0x580 + u16::from(node), d);
        let i = index.to_le_bytes();
        match b[0] >> 5 {
            1 => Some(reply([0x60, i[0], i[1], sub, 0, 0, 0, 0])),
            2 => {
                let v = read(index, sub)?;
                if v.len() <= 4 {
                    let mut d = [0x43 | ((4 - v.len() as u8) << 2), i[0], i[1], sub, 0, 0, 0, 0];
                    d[4..4 + v.len()].copy_from_slice(&v);
                    Some(reply(d))
                } else {
                    *seg = v.clone();
                    let n = (v.len() as u32).to_le_bytes();
                    Some(reply([0x41, i[0], i[1], sub, n[0], n[1], n[2], n[3]]))
                }
            }
            3 => {
                let toggle = b[0] & 0x10;
                let take = seg.len().min(7);
                let chunk: Vec<u8> = seg.drain(..take).collect();
                let mut d = [0u8; 8];
                d[0] = toggle | (((7 - take) as u8) << 1) | u8::from(seg.is_empty());
                d[1..1 + take].copy_from_slice(&chunk);
                Some(reply(d))
            }
            _ => None,
        }
    }

    fn reads(index: u16, sub: u8) -> Option<Vec<u8>> {
        Some(match (index, sub) {
            (0x1000, 0) => 0x0002_0192u32.to_le_bytes().to_vec(),
            (0x1018, 1) => 0xABCu32.to_le_bytes().to_vec(),
            (0x1018, 2) => 0x402u32.to_le_bytes().to_vec(),
            (0x1018, _) => 7u32.to_le_bytes().to_vec(),
            (0x1008, 0) => b"a drive with a long name".to_vec(),
            (0x6061, 0) => vec![8],
            (0x6041, 0) => 0x0040u16.to_le_bytes().to_vec(),
            (0x6064, 0) => (-1234i32).to_le_bytes().to_vec(),
            _ => return None,
        })
    }

    /// Run a bring-up against a server: returns every frame the master sent.
    fn run(p: &Plan, read: &dyn Fn(u16, u8) -> Option<Vec<u8>>, boot: bool) -> (DriveBringUp, Vec<CanFrame>) {
        let mut b = DriveBringUp::new(3);
        let mut sent = Vec::new();
        let mut out = Vec::new();
        b.start(p, 0, &mut |f| out.push(f));
        let mut seg = Vec::new();
        let mut now = 0;
        for _ in 0..400 {
            now += 10_000_000;
            let frames: Vec<CanFrame> = std::mem::take(&mut out);
            for f in frames {
                sent.push(f);
                let reply =
                    if f.id == 0 { boot.then(|| heartbeat(3, NmtState::BootUp)) } else { answer(&f, read, &mut seg) };
                if let Some(r) = reply {
                    b.on_frame(&r, p, now, &mut |f| out.push(f));
                }
            }
            b.poll(p, now, &mut |f| out.push(f));
            if !matches!(b.outcome(), Outcome::Working) && out.is_empty() {
                break;
            }
        }
        (b, sent)
    }

    #[test]
    fn a_drive_is_brought_up_in_the_documented_order() {
        let (b, sent) = run(&plan(), &reads, true);
        assert_eq!(b.outcome(), Outcome::Done);
        assert_eq!(b.identity.vendor_id, 0xABC);
        assert_eq!(b.identity.name(), "a drive with a long name");
        assert_eq!(b.position, -1234);
        assert_eq!(b.statusword, 0x0040);
        assert_eq!(sent[0].payload(), &[0x82, 3]);
        // The writes, in order: (index, sub, value).
        let writes: Vec<(u16, u8, u32)> = sent
            .iter()
            .filter(|f| f.id == 0x603 && f.data[0] >> 5 == 1)
            .map(|f| {
                let d = f.payload();
                (u16::from_le_bytes([d[1], d[2]]), d[3], u32::from_le_bytes([d[4], d[5], d[6], d[7]]))
            })
            .collect();
        let want = vec![
            (0x1400, 1, 0x8000_0203),
            (0x1400, 2, 1),
            (0x1600, 0, 0),
            (0x1600, 1, 0x6040_0010),
            (0x1600, 2, 0x607A_0020),
            (0x1600, 0, 2),
            (0x1400, 1, 0x203),
            (0x1800, 1, 0x8000_0183),
            (0x1800, 2, 1),
            (0x1A00, 0, 0),
            (0x1A00, 1, 0x6041_0010),
            (0x1A00, 2, 0x6064_0020),
            (0x1A00, 0, 2),
            (0x1800, 1, 0x183),
            (0x60C2, 1, 1),
            (0x60C2, 2, 0xFD),
            (0x1017, 0, 100),
            (0x1016, 1, 0x007F_012C),
            (0x6060, 0, 8),
        ];
        assert_eq!(writes, want);
    }

    #[test]
    fn an_abort_names_the_object_and_the_abort() {
        let abort_60c2 = |index: u16, sub: u8| if index == 0x60C2 { None } else { reads(index, sub) };
        let mut b = DriveBringUp::new(3);
        let p = plan();
        let mut out = Vec::new();
        b.start(&p, 0, &mut |f| out.push(f));
        b.on_frame(&heartbeat(3, NmtState::BootUp), &p, 1, &mut |f| out.push(f));
        // Answer everything until the 0x60C2 write, then abort it.
        let mut seg = Vec::new();
        for _ in 0..200 {
            let Some(f) = out.pop() else { break };
            if f.id == 0 {
                continue;
            }
            let d = f.payload();
            let reply = if u16::from_le_bytes([d[1], d[2]]) == 0x60C2 {
                sdo_abort(3, 0x60C2, 1, 0x0602_0000)
            } else {
                answer(&f, &abort_60c2, &mut seg).unwrap()
            };
            b.on_frame(&reply, &p, 2, &mut |f| out.push(f));
        }
        let Outcome::Failed(why) = b.outcome() else { panic!("{:?}", b.outcome()) };
        assert_eq!(why.object(), (0x60C2, 1));
        assert_eq!(
            why.to_string(),
            "SDO write of 0x60C2:1 (interpolation time period) aborted: object does not exist (0x06020000)"
        );
    }

    #[test]
    fn silence_is_a_boot_timeout_then_an_sdo_timeout() {
        let (b, _) = run(&plan(), &reads, false);
        assert_eq!(b.outcome(), Outcome::Failed(Failure::NoBootUp { ms: 2000 }));
        let (b, sent) = run(&plan(), &|_, _| None, true);
        let Outcome::Failed(why) = b.outcome() else { panic!() };
        assert_eq!(why.object(), (0x1000, 0));
        assert_eq!(why.code(), 0x0504_0000);
        assert!(why.to_string().contains("SDO timeout"), "{why}");
        // The timeout is aborted to the drive too.
        assert_eq!(sent.last().unwrap().data[0], 0x80);
    }

    #[test]
    fn identity_and_profile_are_checked() {
        let mut p = plan();
        p.product_code = Some(0x999);
        let (b, _) = run(&p, &reads, true);
        assert_eq!(b.outcome(), Outcome::Failed(Failure::Identity { sub: 2, got: 0x402, want: 0x999 }));
        let not402 = |i: u16, s: u8| if i == 0x1000 { Some(0x0191u32.to_le_bytes().to_vec()) } else { reads(i, s) };
        let (b, _) = run(&plan(), &not402, true);
        assert_eq!(b.outcome(), Outcome::Failed(Failure::NotCia402 { device_type: 0x191 }));
        let stuck = |i: u16, s: u8| if i == 0x6061 { Some(vec![0]) } else { reads(i, s) };
        let (b, _) = run(&plan(), &stuck, true);
        assert_eq!(b.outcome(), Outcome::Failed(Failure::Mode { want: 8, got: 0 }));
    }

    #[test]
    fn cia402_homing_writes_the_method_before_csp() {
        let mut p = plan();
        p.homing_method = Some(37);
        // A drive that is in homing mode, attains home at the third statusword read.
        let polls = std::cell::Cell::new(0);
        let homing = |i: u16, s: u8| match (i, s) {
            (0x6061, 0) => Some(vec![if polls.get() == 0 { 6 } else { 8 }]),
            (0x6041, 0) => {
                polls.set(polls.get() + 1);
                let sw: u16 = if polls.get() >= 3 { 0x1427 } else { 0x0027 };
                Some(sw.to_le_bytes().to_vec())
            }
            _ => reads(i, s),
        };
        let (b, sent) = run(&p, &homing, true);
        assert_eq!(b.outcome(), Outcome::Done);
        let cws: Vec<u8> =
            sent.iter().filter(|f| f.id == 0x603 && f.data[1..3] == [0x40, 0x60]).map(|f| f.data[4]).collect();
        assert_eq!(cws, [0x06, 0x07, 0x0F, 0x1F, 0x06]);
        let i = sent.iter().position(|f| f.id == 0x603 && f.data[1..3] == [0x98, 0x60]).expect("0x6098 written");
        let j = sent.iter().position(|f| f.id == 0x603 && f.data[1..3] == [0x60, 0x60]).expect("0x6060 written");
        assert!(i < j);
        assert_eq!(sent[i].data[4], 37);
    }

    #[test]
    fn cia402_homing_refuses_an_error_and_a_timeout() {
        let mut p = plan();
        p.homing_method = Some(37);
        let sw = |value: u16| {
            move |i: u16, s: u8| match (i, s) {
                (0x6061, 0) => Some(vec![6]),
                (0x6041, 0) => Some(value.to_le_bytes().to_vec()),
                _ => reads(i, s),
            }
        };
        let (b, _) = run(&p, &sw(0x2027), true);
        assert_eq!(b.outcome(), Outcome::Failed(Failure::HomingError { statusword: 0x2027 }));
        p.homing_timeout_ns = 50_000_000;
        let (b, _) = run(&p, &sw(0x0027), true);
        assert_eq!(b.outcome(), Outcome::Failed(Failure::HomingTimeout { ms: 50, statusword: 0x0027 }));
    }
}
