//! CANopen (CiA 301) and drive profile (CiA 402) encoding: pure functions from values to
//! [`CanFrame`]s and back. No I/O, no allocation, no clock.
//!
//! Covered: NMT, SYNC, expedited SDO (download, upload, abort), RPDO1 (controlword, target
//! position 0x607A), TPDO1 (statusword, position actual 0x6064), heartbeat, EMCY, and the
//! CiA 402 statusword / controlword state machine words. Segmented SDO is not supported.

use super::frame::CanFrame;

/// NMT identifier.
pub const NMT_ID: u16 = 0x000;
/// SYNC identifier.
pub const SYNC_ID: u16 = 0x080;
/// EMCY base identifier (0x080 + node).
pub const EMCY_BASE: u16 = 0x080;
/// TPDO1 base identifier (0x180 + node), drive -> master.
pub const TPDO1_BASE: u16 = 0x180;
/// RPDO1 base identifier (0x200 + node), master -> drive.
pub const RPDO1_BASE: u16 = 0x200;
/// SDO server -> client base identifier (0x580 + node), the drive's answers.
pub const SDO_TX_BASE: u16 = 0x580;
/// SDO client -> server base identifier (0x600 + node), the master's requests.
pub const SDO_RX_BASE: u16 = 0x600;
/// Heartbeat / NMT error control base identifier (0x700 + node).
pub const HEARTBEAT_BASE: u16 = 0x700;

/// Object 0x6040: controlword.
pub const OD_CONTROLWORD: u16 = 0x6040;
/// Object 0x6041: statusword.
pub const OD_STATUSWORD: u16 = 0x6041;
/// Object 0x6060: modes of operation (i8).
pub const OD_MODES_OF_OPERATION: u16 = 0x6060;
/// Object 0x6061: modes of operation display (i8).
pub const OD_MODES_DISPLAY: u16 = 0x6061;
/// Object 0x6064: position actual value \[counts\] (i32).
pub const OD_POSITION_ACTUAL: u16 = 0x6064;
/// Object 0x607A: target position \[counts\] (i32).
pub const OD_TARGET_POSITION: u16 = 0x607A;
/// Mode of operation 8: cyclic synchronous position (CSP).
pub const MODE_CSP: i8 = 8;

/// Controlword "shutdown" (-> ready to switch on).
pub const CW_SHUTDOWN: u16 = 0x0006;
/// Controlword "switch on" (-> switched on); also "disable operation" from operation enabled.
pub const CW_SWITCH_ON: u16 = 0x0007;
/// Controlword "enable operation" (-> operation enabled).
pub const CW_ENABLE_OPERATION: u16 = 0x000F;
/// Controlword "quick stop" (-> quick stop active from operation enabled).
pub const CW_QUICK_STOP: u16 = 0x0002;
/// Controlword "disable voltage" (-> switch on disabled).
pub const CW_DISABLE_VOLTAGE: u16 = 0x0000;
/// Controlword "fault reset" (rising edge of bit 7: fault -> switch on disabled).
pub const CW_FAULT_RESET: u16 = 0x0080;

/// Statusword bit 3: fault.
pub const SW_FAULT: u16 = 0x0008;
/// Statusword bit 4: voltage enabled.
pub const SW_VOLTAGE_ENABLED: u16 = 0x0010;
/// Statusword bit 13 in CSP mode: following error.
pub const SW_FOLLOWING_ERROR: u16 = 0x2000;

/// EMCY error code 0x0000: error reset or no error.
pub const EMCY_NO_ERROR: u16 = 0x0000;
/// EMCY error code 0x8611: following error (CiA 402).
pub const EMCY_FOLLOWING_ERROR: u16 = 0x8611;

/// An NMT command (CiA 301).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtCommand {
    /// 0x01: start remote node (-> operational).
    Start = 0x01,
    /// 0x02: stop remote node (-> stopped).
    Stop = 0x02,
    /// 0x80: enter pre-operational.
    EnterPreOperational = 0x80,
    /// 0x81: reset node.
    ResetNode = 0x81,
    /// 0x82: reset communication.
    ResetCommunication = 0x82,
}

impl NmtCommand {
    /// The command of a command specifier byte.
    pub fn from_byte(b: u8) -> Option<Self> {
        Some(match b {
            0x01 => NmtCommand::Start,
            0x02 => NmtCommand::Stop,
            0x80 => NmtCommand::EnterPreOperational,
            0x81 => NmtCommand::ResetNode,
            0x82 => NmtCommand::ResetCommunication,
            _ => return None,
        })
    }
}

/// A node's NMT state as its heartbeat reports it (CiA 301).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtState {
    /// 0x00: boot-up (sent once, after initialisation).
    BootUp = 0x00,
    /// 0x04: stopped.
    Stopped = 0x04,
    /// 0x05: operational.
    Operational = 0x05,
    /// 0x7F: pre-operational.
    PreOperational = 0x7F,
}

impl NmtState {
    /// The state of a heartbeat byte (the toggle bit 7 must be clear).
    pub fn from_byte(b: u8) -> Option<Self> {
        Some(match b {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            _ => return None,
        })
    }
}

/// An emergency message (CiA 301 EMCY).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Emcy {
    /// Emergency error code (0x0000 = error reset / no error; 0x8611 = following error).
    pub code: u16,
    /// Error register, object 0x1001 (bit 0 = generic error).
    pub register: u8,
    /// Manufacturer-specific bytes.
    pub manufacturer: [u8; 5],
}

impl Emcy {
    /// True for the "error reset / no error" message (code 0x0000), which is no fault.
    pub fn is_reset(&self) -> bool {
        self.code == EMCY_NO_ERROR
    }
}

/// An SDO request, client (master) -> server (drive), on 0x600 + node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoRequest {
    /// Expedited download (write) of `size` (1..=4) bytes of `data` (little-endian).
    Download {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Value bytes, little-endian; bytes past `size` are zero.
        data: [u8; 4],
        /// Number of value bytes (1..=4; 4 when the request does not say).
        size: u8,
    },
    /// Upload (read) request.
    Upload {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// Abort from the client.
    Abort {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Abort code.
        code: u32,
    },
}

/// An SDO response, server (drive) -> client (master), on 0x580 + node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoResponse {
    /// The download was done.
    DownloadAck {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
    },
    /// Expedited upload response carrying `size` (1..=4) bytes.
    Upload {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Value bytes, little-endian; bytes past `size` are zero.
        data: [u8; 4],
        /// Number of value bytes (1..=4; 4 when the response does not say).
        size: u8,
    },
    /// The server refused: abort code (e.g. 0x06090030 value range exceeded).
    Abort {
        /// Object index.
        index: u16,
        /// Sub-index.
        sub: u8,
        /// Abort code.
        code: u32,
    },
}

/// A value written or read by expedited SDO, with its CANopen type width.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoValue {
    /// INTEGER8.
    I8(i8),
    /// UNSIGNED8.
    U8(u8),
    /// INTEGER16.
    I16(i16),
    /// UNSIGNED16.
    U16(u16),
    /// INTEGER32.
    I32(i32),
    /// UNSIGNED32.
    U32(u32),
}

impl SdoValue {
    /// Little-endian bytes, zero-padded to 4, and the number that count.
    pub fn to_bytes(self) -> ([u8; 4], u8) {
        let mut d = [0u8; 4];
        let n = match self {
            SdoValue::I8(v) => {
                d[0] = v as u8;
                1
            }
            SdoValue::U8(v) => {
                d[0] = v;
                1
            }
            SdoValue::I16(v) => {
                d[..2].copy_from_slice(&v.to_le_bytes());
                2
            }
            SdoValue::U16(v) => {
                d[..2].copy_from_slice(&v.to_le_bytes());
                2
            }
            SdoValue::I32(v) => {
                d = v.to_le_bytes();
                4
            }
            SdoValue::U32(v) => {
                d = v.to_le_bytes();
                4
            }
        };
        (d, n)
    }
}

/// Every frame of this protocol, classified.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Message {
    /// NMT command to `node` (0 = every node).
    Nmt {
        /// The command.
        command: NmtCommand,
        /// Addressed node, 0 = all.
        node: u8,
    },
    /// SYNC, with the optional 1-byte counter.
    Sync {
        /// SYNC counter, if the producer sends one.
        counter: Option<u8>,
    },
    /// Emergency from `node`.
    Emcy {
        /// Producing node.
        node: u8,
        /// The message.
        emcy: Emcy,
    },
    /// TPDO1 from `node`: statusword and position actual.
    Tpdo1 {
        /// Producing node.
        node: u8,
        /// Statusword 0x6041.
        statusword: u16,
        /// Position actual 0x6064 \[counts\].
        position: i32,
    },
    /// RPDO1 to `node`: controlword and target position.
    Rpdo1 {
        /// Addressed node.
        node: u8,
        /// Controlword 0x6040.
        controlword: u16,
        /// Target position 0x607A \[counts\].
        target: i32,
    },
    /// SDO request to `node`.
    SdoRequest {
        /// Addressed server node.
        node: u8,
        /// The request.
        request: SdoRequest,
    },
    /// SDO response from `node`.
    SdoResponse {
        /// Answering server node.
        node: u8,
        /// The response.
        response: SdoResponse,
    },
    /// Heartbeat (or boot-up) of `node`.
    Heartbeat {
        /// Producing node.
        node: u8,
        /// Its NMT state.
        state: NmtState,
    },
}

/// A frame that is not a well-formed message of this protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum DecodeError {
    /// The id is no object this protocol uses (or a remote request).
    #[error("CAN id {0:#05x} is not a known CANopen object")]
    UnknownId(u16),
    /// The id is known but the length is wrong.
    #[error("CAN id {id:#05x}: {len} data bytes, expected {expected}")]
    WrongLength {
        /// The frame's id.
        id: u16,
        /// Its length.
        len: u8,
        /// The length this object needs.
        expected: u8,
    },
    /// An NMT command byte that CiA 301 does not define.
    #[error("unknown NMT command {0:#04x}")]
    BadNmtCommand(u8),
    /// A heartbeat state byte that CiA 301 does not define.
    #[error("unknown heartbeat state {0:#04x}")]
    BadHeartbeatState(u8),
    /// An SDO command specifier this codec does not handle (e.g. segmented transfer).
    #[error("unsupported SDO command specifier {0:#04x}")]
    BadSdoCommand(u8),
}

/// NMT command frame: id 0x000, `[cmd, node]` (node 0 = all).
pub fn nmt(command: NmtCommand, node: u8) -> CanFrame {
    CanFrame::fixed(NMT_ID, [command as u8, node])
}

/// SYNC frame: id 0x080, no data.
pub fn sync() -> CanFrame {
    CanFrame::fixed(SYNC_ID, [])
}

/// Heartbeat frame of `node`: id 0x700 + node, `[state]`.
pub fn heartbeat(node: u8, state: NmtState) -> CanFrame {
    CanFrame::fixed(HEARTBEAT_BASE + u16::from(node), [state as u8])
}

/// EMCY frame of `node`: id 0x080 + node, code LE, error register, 5 manufacturer bytes.
pub fn emcy(node: u8, e: &Emcy) -> CanFrame {
    let c = e.code.to_le_bytes();
    let m = e.manufacturer;
    CanFrame::fixed(EMCY_BASE + u16::from(node), [c[0], c[1], e.register, m[0], m[1], m[2], m[3], m[4]])
}

/// RPDO1 to `node`: id 0x200 + node, controlword u16 LE, target position i32 LE \[counts\].
pub fn rpdo1(node: u8, controlword: u16, target: i32) -> CanFrame {
    let c = controlword.to_le_bytes();
    let t = target.to_le_bytes();
    CanFrame::fixed(RPDO1_BASE + u16::from(node), [c[0], c[1], t[0], t[1], t[2], t[3]])
}

/// TPDO1 of `node`: id 0x180 + node, statusword u16 LE, position actual i32 LE \[counts\].
pub fn tpdo1(node: u8, statusword: u16, position: i32) -> CanFrame {
    let s = statusword.to_le_bytes();
    let p = position.to_le_bytes();
    CanFrame::fixed(TPDO1_BASE + u16::from(node), [s[0], s[1], p[0], p[1], p[2], p[3]])
}

fn sdo_frame(base: u16, node: u8, cs: u8, index: u16, sub: u8, data: [u8; 4]) -> CanFrame {
    let i = index.to_le_bytes();
    CanFrame::fixed(base + u16::from(node), [cs, i[0], i[1], sub, data[0], data[1], data[2], data[3]])
}

/// Expedited SDO download (write) to `node`: e.g. 0x6060:00 = I8(8) -> `[0x2F, 0x60, 0x60, 0x00, 0x08, 0, 0, 0]`.
pub fn sdo_download(node: u8, index: u16, sub: u8, value: SdoValue) -> CanFrame {
    let (d, n) = value.to_bytes();
    // ccs = 1, expedited (e = 1), size indicated (s = 1), n = 4 - size unused bytes.
    let cs = 0x20 | ((4 - n) << 2) | 0x03;
    sdo_frame(SDO_RX_BASE, node, cs, index, sub, d)
}

/// SDO upload (read) request to `node`: `[0x40, idx lo, idx hi, sub, 0, 0, 0, 0]`.
pub fn sdo_upload_request(node: u8, index: u16, sub: u8) -> CanFrame {
    sdo_frame(SDO_RX_BASE, node, 0x40, index, sub, [0; 4])
}

/// SDO download acknowledgement from `node`: `[0x60, idx lo, idx hi, sub, 0, 0, 0, 0]`.
pub fn sdo_download_ack(node: u8, index: u16, sub: u8) -> CanFrame {
    sdo_frame(SDO_TX_BASE, node, 0x60, index, sub, [0; 4])
}

/// Expedited SDO upload response from `node`, e.g. I8 -> command byte 0x4F, I32 -> 0x43.
pub fn sdo_upload_response(node: u8, index: u16, sub: u8, value: SdoValue) -> CanFrame {
    let (d, n) = value.to_bytes();
    let cs = 0x40 | ((4 - n) << 2) | 0x03;
    sdo_frame(SDO_TX_BASE, node, cs, index, sub, d)
}

/// SDO abort from `node` (server side): `[0x80, idx lo, idx hi, sub, code LE]`.
pub fn sdo_abort(node: u8, index: u16, sub: u8, code: u32) -> CanFrame {
    sdo_frame(SDO_TX_BASE, node, 0x80, index, sub, code.to_le_bytes())
}

fn need(f: &CanFrame, expected: u8) -> Result<(), DecodeError> {
    if f.len == expected { Ok(()) } else { Err(DecodeError::WrongLength { id: f.id, len: f.len, expected }) }
}

fn le16(d: &[u8; 8], at: usize) -> u16 {
    u16::from_le_bytes([d[at], d[at + 1]])
}

fn le32(d: &[u8; 8], at: usize) -> i32 {
    i32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]])
}

/// Expedited size from a command byte with the `e` and `s` bits: 4 - n, or 4 when unsized.
fn expedited_size(cs: u8) -> u8 {
    if cs & 0x01 != 0 { 4 - ((cs >> 2) & 0x03) } else { 4 }
}

/// Classify any frame; malformed frames (wrong length, unknown id, bad command byte) are errors.
pub fn decode(f: &CanFrame) -> Result<Message, DecodeError> {
    if f.rtr {
        return Err(DecodeError::UnknownId(f.id));
    }
    let id = f.id;
    let d = &f.data;
    let node = (id & 0x7F) as u8;
    let base = id & !0x7F;
    if id == NMT_ID {
        need(f, 2)?;
        let command = NmtCommand::from_byte(d[0]).ok_or(DecodeError::BadNmtCommand(d[0]))?;
        return Ok(Message::Nmt { command, node: d[1] });
    }
    if id == SYNC_ID {
        return match f.len {
            0 => Ok(Message::Sync { counter: None }),
            1 => Ok(Message::Sync { counter: Some(d[0]) }),
            _ => Err(DecodeError::WrongLength { id, len: f.len, expected: 0 }),
        };
    }
    if node == 0 {
        return Err(DecodeError::UnknownId(id));
    }
    match base {
        EMCY_BASE => {
            need(f, 8)?;
            let emcy = Emcy { code: le16(d, 0), register: d[2], manufacturer: [d[3], d[4], d[5], d[6], d[7]] };
            Ok(Message::Emcy { node, emcy })
        }
        TPDO1_BASE => {
            need(f, 6)?;
            Ok(Message::Tpdo1 { node, statusword: le16(d, 0), position: le32(d, 2) })
        }
        RPDO1_BASE => {
            need(f, 6)?;
            Ok(Message::Rpdo1 { node, controlword: le16(d, 0), target: le32(d, 2) })
        }
        SDO_RX_BASE | SDO_TX_BASE => {
            need(f, 8)?;
            let cs = d[0];
            let index = le16(d, 1);
            let sub = d[3];
            let data = [d[4], d[5], d[6], d[7]];
            let code = u32::from_le_bytes(data);
            if base == SDO_RX_BASE {
                let request = match cs {
                    0x80 => SdoRequest::Abort { index, sub, code },
                    0x40 => SdoRequest::Upload { index, sub },
                    // ccs = 1 with e = 1: expedited download.
                    c if c & 0xE2 == 0x22 => SdoRequest::Download { index, sub, data, size: expedited_size(c) },
                    c => return Err(DecodeError::BadSdoCommand(c)),
                };
                Ok(Message::SdoRequest { node, request })
            } else {
                let response = match cs {
                    0x80 => SdoResponse::Abort { index, sub, code },
                    0x60 => SdoResponse::DownloadAck { index, sub },
                    // scs = 2 with e = 1: expedited upload.
                    c if c & 0xE2 == 0x42 => SdoResponse::Upload { index, sub, data, size: expedited_size(c) },
                    c => return Err(DecodeError::BadSdoCommand(c)),
                };
                Ok(Message::SdoResponse { node, response })
            }
        }
        HEARTBEAT_BASE => {
            need(f, 1)?;
            let state = NmtState::from_byte(d[0]).ok_or(DecodeError::BadHeartbeatState(d[0]))?;
            Ok(Message::Heartbeat { node, state })
        }
        _ => Err(DecodeError::UnknownId(id)),
    }
}

/// The CiA 402 power drive state machine state, as the statusword reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DriveState {
    /// Not ready to switch on (statusword & 0x4F == 0x00).
    NotReadyToSwitchOn,
    /// Switch on disabled (& 0x4F == 0x40).
    SwitchOnDisabled,
    /// Ready to switch on (& 0x6F == 0x21).
    ReadyToSwitchOn,
    /// Switched on (& 0x6F == 0x23).
    SwitchedOn,
    /// Operation enabled (& 0x6F == 0x27).
    OperationEnabled,
    /// Quick stop active (& 0x6F == 0x07).
    QuickStopActive,
    /// Fault reaction active (& 0x4F == 0x0F).
    FaultReactionActive,
    /// Fault (& 0x4F == 0x08).
    Fault,
}

impl DriveState {
    /// Decode a statusword with the standard masks 0x004F / 0x006F; `None` for an undefined pattern.
    pub fn from_statusword(sw: u16) -> Option<Self> {
        Some(match (sw & 0x004F, sw & 0x006F) {
            (0x0000, _) => DriveState::NotReadyToSwitchOn,
            (0x0040, _) => DriveState::SwitchOnDisabled,
            (0x000F, _) => DriveState::FaultReactionActive,
            (0x0008, _) => DriveState::Fault,
            (_, 0x0021) => DriveState::ReadyToSwitchOn,
            (_, 0x0023) => DriveState::SwitchedOn,
            (_, 0x0027) => DriveState::OperationEnabled,
            (_, 0x0007) => DriveState::QuickStopActive,
            _ => return None,
        })
    }

    /// The state's bits of a statusword (bits 0, 1, 2, 3, 5, 6), the canonical pattern.
    pub fn statusword_bits(self) -> u16 {
        match self {
            DriveState::NotReadyToSwitchOn => 0x0000,
            DriveState::SwitchOnDisabled => 0x0040,
            DriveState::ReadyToSwitchOn => 0x0021,
            DriveState::SwitchedOn => 0x0023,
            DriveState::OperationEnabled => 0x0027,
            DriveState::QuickStopActive => 0x0007,
            DriveState::FaultReactionActive => 0x000F,
            DriveState::Fault => 0x0008,
        }
    }

    /// Short name for telemetry (`"operation_enabled"`).
    pub fn name(self) -> &'static str {
        match self {
            DriveState::NotReadyToSwitchOn => "not_ready_to_switch_on",
            DriveState::SwitchOnDisabled => "switch_on_disabled",
            DriveState::ReadyToSwitchOn => "ready_to_switch_on",
            DriveState::SwitchedOn => "switched_on",
            DriveState::OperationEnabled => "operation_enabled",
            DriveState::QuickStopActive => "quick_stop_active",
            DriveState::FaultReactionActive => "fault_reaction_active",
            DriveState::Fault => "fault",
        }
    }
}

/// True when the statusword's fault bit (0x0008) is set.
pub fn statusword_fault(sw: u16) -> bool {
    sw & SW_FAULT != 0
}

/// True when the statusword's following error bit (0x2000, bit 13 in CSP) is set.
pub fn statusword_following_error(sw: u16) -> bool {
    sw & SW_FOLLOWING_ERROR != 0
}

/// A device control command decoded from a controlword (CiA 402 Table "command coding").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ControlCommand {
    /// xxxx x110: shutdown.
    Shutdown,
    /// x0111: switch on (or disable operation from operation enabled).
    SwitchOn,
    /// x1111: enable operation (switch on + enable operation).
    EnableOperation,
    /// xxx0x: disable voltage.
    DisableVoltage,
    /// xx01x: quick stop.
    QuickStop,
}

impl ControlCommand {
    /// Decode bits 0..3 (bit 7, fault reset, is an edge handled by the state machine).
    pub fn from_controlword(cw: u16) -> Option<Self> {
        if cw & 0x0002 == 0 {
            Some(ControlCommand::DisableVoltage)
        } else if cw & 0x0006 == 0x0002 {
            Some(ControlCommand::QuickStop)
        } else if cw & 0x0007 == 0x0006 {
            Some(ControlCommand::Shutdown)
        } else if cw & 0x000F == 0x0007 {
            Some(ControlCommand::SwitchOn)
        } else if cw & 0x000F == 0x000F {
            Some(ControlCommand::EnableOperation)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sdo_write_of_mode_csp_has_the_documented_bytes() {
        let f = sdo_download(3, OD_MODES_OF_OPERATION, 0, SdoValue::I8(MODE_CSP));
        assert_eq!(f.id, 0x603);
        assert_eq!(f.payload(), &[0x2F, 0x60, 0x60, 0x00, 0x08, 0, 0, 0]);
        // 2-byte and 4-byte writes: 0x2B and 0x23.
        assert_eq!(sdo_download(1, 0x6040, 0, SdoValue::U16(0x0F)).data[0], 0x2B);
        assert_eq!(
            sdo_download(1, 0x607A, 0, SdoValue::I32(-1)).payload(),
            &[0x23, 0x7A, 0x60, 0, 0xFF, 0xFF, 0xFF, 0xFF]
        );
    }

    #[test]
    fn controlword_constants_decode_to_their_commands() {
        use ControlCommand::*;
        assert_eq!(ControlCommand::from_controlword(CW_SHUTDOWN), Some(Shutdown));
        assert_eq!(ControlCommand::from_controlword(CW_SWITCH_ON), Some(SwitchOn));
        assert_eq!(ControlCommand::from_controlword(CW_ENABLE_OPERATION), Some(EnableOperation));
        assert_eq!(ControlCommand::from_controlword(CW_QUICK_STOP), Some(QuickStop));
        assert_eq!(ControlCommand::from_controlword(CW_DISABLE_VOLTAGE), Some(DisableVoltage));
        assert_eq!(ControlCommand::from_controlword(CW_FAULT_RESET), Some(DisableVoltage));
        assert_eq!(ControlCommand::from_controlword(0x000E), Some(Shutdown));
    }

    #[test]
    fn every_canonical_state_decodes_to_itself() {
        use DriveState::*;
        for s in [
            NotReadyToSwitchOn,
            SwitchOnDisabled,
            ReadyToSwitchOn,
            SwitchedOn,
            OperationEnabled,
            QuickStopActive,
            FaultReactionActive,
            Fault,
        ] {
            assert_eq!(DriveState::from_statusword(s.statusword_bits()), Some(s));
            // Bits outside the masks (voltage enabled, warning, following error) do not matter.
            assert_eq!(DriveState::from_statusword(s.statusword_bits() | 0x2290), Some(s));
        }
    }
}
