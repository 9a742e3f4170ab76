//! The SDO client (CiA 301 section 7.2.4): one transfer at a time to one server, expedited
//! or segmented, upload (read) or download (write), as a pure state machine from frames to
//! frames. The caller sends what [`Transfer::upload`] / [`Transfer::download`] return, feeds
//! every frame from 0x580 + node to [`Transfer::on_frame`] and sends what it answers, and
//! calls [`Transfer::timed_out`] when `drive.sdo_timeout_ms` passes without an answer.
//!
//! Every answer is checked: the index and sub-index of the initiate response, the command
//! specifier for the phase, the toggle bit of every segment, the announced size against
//! what arrives. A protocol violation ends the transfer with the abort the standard names
//! (which the client sends to the server too); an abort from the server ends it with the
//! server's code. Names of the codes: [`abort_name`].
//!
//! No allocation: a transfer holds at most [`MAX_SDO_BYTES`] bytes (a device name, a
//! mapping value); a server announcing more is aborted with "out of memory" before any
//! segment is asked for.

use super::cia402::{SDO_RX_BASE, SDO_TX_BASE};
use super::frame::CanFrame;

/// Most bytes one transfer carries either way.
pub const MAX_SDO_BYTES: usize = 256;

/// Abort 0x05030000: toggle bit not alternated.
pub const ABORT_TOGGLE: u32 = 0x0503_0000;
/// Abort 0x05040000: SDO timeout.
pub const ABORT_TIMEOUT: u32 = 0x0504_0000;
/// Abort 0x05040001: command specifier not valid or unknown.
pub const ABORT_COMMAND: u32 = 0x0504_0001;
/// Abort 0x05040005: out of memory.
pub const ABORT_MEMORY: u32 = 0x0504_0005;
/// Abort 0x06010001: read of a write-only object.
pub const ABORT_WRITE_ONLY: u32 = 0x0601_0001;
/// Abort 0x06010002: write of a read-only object.
pub const ABORT_READ_ONLY: u32 = 0x0601_0002;
/// Abort 0x06020000: object does not exist.
pub const ABORT_NO_OBJECT: u32 = 0x0602_0000;
/// Abort 0x06040041: object cannot be mapped.
pub const ABORT_NOT_MAPPABLE: u32 = 0x0604_0041;
/// Abort 0x06040042: mapping exceeds PDO length.
pub const ABORT_PDO_LENGTH: u32 = 0x0604_0042;
/// Abort 0x06070010: data type does not match, length does not match.
pub const ABORT_LENGTH: u32 = 0x0607_0010;
/// Abort 0x06090011: sub-index does not exist.
pub const ABORT_NO_SUBINDEX: u32 = 0x0609_0011;
/// Abort 0x06090030: value out of range.
pub const ABORT_VALUE_RANGE: u32 = 0x0609_0030;
/// Abort 0x08000000: general error.
pub const ABORT_GENERAL: u32 = 0x0800_0000;
/// Abort 0x08000020: data cannot be transferred or stored.
pub const ABORT_NOT_STORED: u32 = 0x0800_0020;
/// Abort 0x08000022: not in this device state.
pub const ABORT_DEVICE_STATE: u32 = 0x0800_0022;

/// Every abort code of CiA 301 (table 22) with its name, in code order.
pub const ABORTS: &[(u32, &str)] = &[
    (ABORT_TOGGLE, "toggle bit not alternated"),
    (ABORT_TIMEOUT, "SDO timeout"),
    (ABORT_COMMAND, "command specifier not valid or unknown"),
    (0x0504_0002, "invalid block size"),
    (0x0504_0003, "invalid sequence number"),
    (0x0504_0004, "CRC error"),
    (ABORT_MEMORY, "out of memory"),
    (0x0601_0000, "unsupported access to an object"),
    (ABORT_WRITE_ONLY, "read of a write-only object"),
    (ABORT_READ_ONLY, "write of a read-only object"),
    (ABORT_NO_OBJECT, "object does not exist"),
    (ABORT_NOT_MAPPABLE, "object cannot be mapped"),
    (ABORT_PDO_LENGTH, "mapping exceeds PDO length"),
    (0x0604_0043, "general parameter incompatibility"),
    (0x0604_0047, "general internal incompatibility in the device"),
    (0x0606_0000, "access failed due to a hardware error"),
    (ABORT_LENGTH, "data type does not match, length does not match"),
    (0x0607_0012, "data type does not match, length too high"),
    (0x0607_0013, "data type does not match, length too low"),
    (ABORT_NO_SUBINDEX, "sub-index does not exist"),
    (ABORT_VALUE_RANGE, "value out of range"),
    (0x0609_0031, "value too high"),
    (0x0609_0032, "value too low"),
    (0x0609_0036, "maximum value is less than minimum value"),
    (0x060A_0023, "resource not available: SDO connection"),
    (ABORT_GENERAL, "general error"),
    (ABORT_NOT_STORED, "data cannot be transferred or stored"),
    (0x0800_0021, "data cannot be transferred or stored because of local control"),
    (ABORT_DEVICE_STATE, "not in this device state"),
    (0x0800_0023, "no object dictionary"),
    (0x0800_0024, "no data available"),
];

/// The name of an SDO abort code ([`ABORTS`]), or `"unknown abort code"`.
pub fn abort_name(code: u32) -> &'static str {
    ABORTS.iter().find(|(c, _)| *c == code).map_or("unknown abort code", |(_, name)| name)
}

/// The bytes of a transfer: what an upload read, what a download writes.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct SdoData {
    bytes: [u8; MAX_SDO_BYTES],
    len: usize,
}

impl SdoData {
    /// Up to [`MAX_SDO_BYTES`] bytes; `None` when `b` is longer.
    pub fn from_slice(b: &[u8]) -> Option<SdoData> {
        let mut d = SdoData { bytes: [0; MAX_SDO_BYTES], len: 0 };
        d.push(b).then_some(d)
    }

    /// The bytes.
    pub fn as_slice(&self) -> &[u8] {
        &self.bytes[..self.len]
    }

    /// An unsigned little-endian value of up to 4 bytes (a longer one: its first 4).
    pub fn as_u32(&self) -> u32 {
        let mut b = [0u8; 4];
        let n = self.len.min(4);
        b[..n].copy_from_slice(&self.bytes[..n]);
        u32::from_le_bytes(b)
    }

    fn push(&mut self, b: &[u8]) -> bool {
        if self.len + b.len() > MAX_SDO_BYTES {
            return false;
        }
        self.bytes[self.len..self.len + b.len()].copy_from_slice(b);
        self.len += b.len();
        true
    }
}

impl std::fmt::Debug for SdoData {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SdoData({:02X?})", self.as_slice())
    }
}

/// A transfer that ended without its data: the object, the abort code, and who aborted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SdoAbort {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// The abort code.
    pub code: u32,
    /// True when the server sent the abort; false when the client did (a protocol
    /// violation, a timeout).
    pub by_server: bool,
}

impl std::fmt::Display for SdoAbort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let who = if self.by_server { "aborted by the drive" } else { "aborted" };
        write!(f, "SDO {:#06X}:{} {who}: {} ({:#010X})", self.index, self.sub, abort_name(self.code), self.code)
    }
}

impl std::error::Error for SdoAbort {}

/// What a frame did to a transfer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Not this transfer's (another id, or an answer while none is due): nothing changed.
    Ignored,
    /// Send this frame and wait for the next answer.
    Send(CanFrame),
    /// Done: an upload's bytes are [`Transfer::data`].
    Done,
    /// Ended on an abort; the client's own abort is to be sent (the server's needs no answer).
    Failed(SdoAbort, Option<CanFrame>),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// The initiate request is out.
    Initiate,
    /// Segments are going (download) or coming (upload).
    Segments,
    /// Ended.
    Over,
}

/// One SDO transfer with one server.
#[derive(Debug, Clone, Copy)]
pub struct Transfer {
    node: u8,
    index: u16,
    sub: u8,
    upload: bool,
    phase: Phase,
    toggle: bool,
    /// An upload's announced size (segmented, size indicated).
    size: Option<usize>,
    data: SdoData,
    /// A download's bytes sent so far (segmented).
    sent: usize,
    /// A download's last segment is out.
    last_sent: bool,
}

impl Transfer {
    fn new(node: u8, index: u16, sub: u8, upload: bool, data: SdoData) -> Transfer {
        Transfer {
            node,
            index,
            sub,
            upload,
            phase: Phase::Initiate,
            toggle: false,
            size: None,
            data,
            sent: 0,
            last_sent: false,
        }
    }

    fn frame(&self, b: [u8; 8]) -> CanFrame {
        CanFrame::fixed(SDO_RX_BASE + u16::from(self.node), b)
    }

    fn with_object(&self, cs: u8, tail: [u8; 4]) -> [u8; 8] {
        let i = self.index.to_le_bytes();
        [cs, i[0], i[1], self.sub, tail[0], tail[1], tail[2], tail[3]]
    }

    /// Read `index:sub` of `node`: the transfer and its initiate request.
    pub fn upload(node: u8, index: u16, sub: u8) -> (Transfer, CanFrame) {
        let t = Transfer::new(node, index, sub, true, SdoData { bytes: [0; MAX_SDO_BYTES], len: 0 });
        let f = t.frame(t.with_object(0x40, [0; 4]));
        (t, f)
    }

    /// Write `data` to `index:sub` of `node`: expedited up to 4 bytes, segmented beyond;
    /// `None` when `data` is empty or longer than [`MAX_SDO_BYTES`].
    pub fn download(node: u8, index: u16, sub: u8, data: &[u8]) -> Option<(Transfer, CanFrame)> {
        if data.is_empty() {
            return None;
        }
        let d = SdoData::from_slice(data)?;
        let t = Transfer::new(node, index, sub, false, d);
        let f = if data.len() <= 4 {
            // ccs 1, n = 4 - len unused bytes, expedited, size indicated.
            let mut tail = [0u8; 4];
            tail[..data.len()].copy_from_slice(data);
            t.frame(t.with_object(0x23 | (((4 - data.len()) as u8) << 2), tail))
        } else {
            t.frame(t.with_object(0x21, (data.len() as u32).to_le_bytes()))
        };
        Some((t, f))
    }

    /// The object this transfer reads or writes.
    pub fn object(&self) -> (u16, u8) {
        (self.index, self.sub)
    }

    /// What an upload has read (all of it once [`Step::Done`]); a download's bytes.
    pub fn data(&self) -> &SdoData {
        &self.data
    }

    /// True once the transfer has ended (done or failed).
    pub fn is_over(&self) -> bool {
        self.phase == Phase::Over
    }

    /// No answer within the timeout: the transfer ends, and the abort to send.
    pub fn timed_out(&mut self) -> (SdoAbort, CanFrame) {
        self.phase = Phase::Over;
        (self.abort_code(ABORT_TIMEOUT), self.abort_frame(ABORT_TIMEOUT))
    }

    fn abort_code(&self, code: u32) -> SdoAbort {
        SdoAbort { index: self.index, sub: self.sub, code, by_server: false }
    }

    fn abort_frame(&self, code: u32) -> CanFrame {
        self.frame(self.with_object(0x80, code.to_le_bytes()))
    }

    /// End the transfer on our own abort `code`.
    fn fail(&mut self, code: u32) -> Step {
        self.phase = Phase::Over;
        Step::Failed(self.abort_code(code), Some(self.abort_frame(code)))
    }

    /// One frame from the bus: the next step.
    pub fn on_frame(&mut self, f: &CanFrame) -> Step {
        if self.phase == Phase::Over || f.id != SDO_TX_BASE + u16::from(self.node) {
            return Step::Ignored;
        }
        let Ok(b) = <[u8; 8]>::try_from(f.payload()) else {
            // An SDO frame is always 8 bytes long.
            return self.fail(ABORT_COMMAND);
        };
        let scs = b[0] >> 5;
        let object = (u16::from_le_bytes([b[1], b[2]]), b[3]);
        if scs == 4 {
            // An abort names its object; one for another object is not this transfer's.
            if object != (self.index, self.sub) {
                return Step::Ignored;
            }
            self.phase = Phase::Over;
            let code = u32::from_le_bytes([b[4], b[5], b[6], b[7]]);
            return Step::Failed(SdoAbort { index: self.index, sub: self.sub, code, by_server: true }, None);
        }
        match (self.phase, self.upload) {
            (Phase::Initiate, true) => self.upload_initiated(scs, object, b),
            (Phase::Segments, true) => self.upload_segment(scs, b),
            (Phase::Initiate, false) => self.download_initiated(scs, object),
            (Phase::Segments, false) => self.download_segment_acked(scs, b),
            (Phase::Over, _) => Step::Ignored,
        }
    }

    fn upload_initiated(&mut self, scs: u8, object: (u16, u8), b: [u8; 8]) -> Step {
        if scs != 2 {
            return self.fail(ABORT_COMMAND);
        }
        if object != (self.index, self.sub) {
            return self.fail(ABORT_GENERAL);
        }
        let (expedited, sized) = (b[0] & 0x02 != 0, b[0] & 0x01 != 0);
        if expedited {
            let n = if sized { usize::from((b[0] >> 2) & 0x03) } else { 0 };
            self.data.push(&b[4..8 - n]);
            self.phase = Phase::Over;
            return Step::Done;
        }
        if sized {
            let size = u32::from_le_bytes([b[4], b[5], b[6], b[7]]) as usize;
            if size > MAX_SDO_BYTES {
                return self.fail(ABORT_MEMORY);
            }
            self.size = Some(size);
        }
        self.phase = Phase::Segments;
        Step::Send(self.frame([0x60, 0, 0, 0, 0, 0, 0, 0]))
    }

    fn upload_segment(&mut self, scs: u8, b: [u8; 8]) -> Step {
        if scs != 0 {
            return self.fail(ABORT_COMMAND);
        }
        if (b[0] & 0x10 != 0) != self.toggle {
            return self.fail(ABORT_TOGGLE);
        }
        let unused = usize::from((b[0] >> 1) & 0x07);
        let last = b[0] & 0x01 != 0;
        if !self.data.push(&b[1..8 - unused]) || self.size.is_some_and(|s| self.data.len > s) {
            return self.fail(if self.size.is_some() { ABORT_LENGTH } else { ABORT_MEMORY });
        }
        if last {
            if self.size.is_some_and(|s| self.data.len != s) {
                return self.fail(ABORT_LENGTH);
            }
            self.phase = Phase::Over;
            return Step::Done;
        }
        self.toggle = !self.toggle;
        Step::Send(self.frame([0x60 | if self.toggle { 0x10 } else { 0 }, 0, 0, 0, 0, 0, 0, 0]))
    }

    fn download_initiated(&mut self, scs: u8, object: (u16, u8)) -> Step {
        if scs != 3 {
            return self.fail(ABORT_COMMAND);
        }
        if object != (self.index, self.sub) {
            return self.fail(ABORT_GENERAL);
        }
        if self.data.len <= 4 {
            self.phase = Phase::Over;
            return Step::Done;
        }
        self.phase = Phase::Segments;
        Step::Send(self.next_segment())
    }

    fn next_segment(&mut self) -> CanFrame {
        let rest = &self.data.as_slice()[self.sent..];
        let n = rest.len().min(7);
        let last = n == rest.len();
        let mut b = [0u8; 8];
        b[0] = (if self.toggle { 0x10 } else { 0 }) | (((7 - n) as u8) << 1) | u8::from(last);
        b[1..1 + n].copy_from_slice(&rest[..n]);
        self.sent += n;
        self.last_sent = last;
        self.frame(b)
    }

    fn download_segment_acked(&mut self, scs: u8, b: [u8; 8]) -> Step {
        if scs != 1 {
            return self.fail(ABORT_COMMAND);
        }
        if (b[0] & 0x10 != 0) != self.toggle {
            return self.fail(ABORT_TOGGLE);
        }
        if self.last_sent {
            self.phase = Phase::Over;
            return Step::Done;
        }
        self.toggle = !self.toggle;
        Step::Send(self.next_segment())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn answer(node: u8, b: [u8; 8]) -> CanFrame {
        CanFrame::fixed(SDO_TX_BASE + u16::from(node), b)
    }

    fn sent(s: Step) -> [u8; 8] {
        match s {
            Step::Send(f) => f.payload().try_into().unwrap(),
            other => panic!("expected a frame to send, got {other:?}"),
        }
    }

    /// CiA 301's expedited upload: request 0x40, answer 0x4B (2 bytes, n = 2).
    #[test]
    fn an_expedited_upload_reads_the_bytes_the_answer_says() {
        let (mut t, f) = Transfer::upload(5, 0x6041, 0);
        assert_eq!(f.id, 0x605);
        assert_eq!(f.payload(), [0x40, 0x41, 0x60, 0x00, 0, 0, 0, 0]);
        let s = t.on_frame(&answer(5, [0x4B, 0x41, 0x60, 0x00, 0x37, 0x06, 0xAA, 0xAA]));
        assert_eq!(s, Step::Done);
        let d = t.data();
        assert_eq!(d.as_slice(), [0x37, 0x06]);
        assert_eq!(d.as_u32(), 0x0637);
        assert!(t.is_over());
        // Expedited without size: all 4 bytes.
        let (mut t, _) = Transfer::upload(5, 0x1000, 0);
        assert_eq!(t.on_frame(&answer(5, [0x42, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00])), Step::Done);
        assert_eq!(t.data().as_u32(), 0x0002_0192);
    }

    /// A segmented upload of 0x1008 "tendon-drive" (12 bytes): the initiate answer says
    /// the size, two segments follow with the toggle alternating, the last with c = 1 and
    /// n = 2 unused bytes.
    #[test]
    fn a_segmented_upload_alternates_the_toggle_and_checks_the_size() {
        let (mut t, _) = Transfer::upload(3, 0x1008, 0);
        let req = sent(t.on_frame(&answer(3, [0x41, 0x08, 0x10, 0x00, 12, 0, 0, 0])));
        assert_eq!(req, [0x60, 0, 0, 0, 0, 0, 0, 0]);
        let req = sent(t.on_frame(&answer(3, [0x00, b't', b'e', b'n', b'd', b'o', b'n', b'-'])));
        assert_eq!(req, [0x70, 0, 0, 0, 0, 0, 0, 0]);
        let last = 0x10 | (2 << 1) | 1;
        let s = t.on_frame(&answer(3, [last, b'd', b'r', b'i', b'v', b'e', 0, 0]));
        assert_eq!(s, Step::Done);
        assert_eq!(t.data().as_slice(), b"tendon-drive");
    }

    #[test]
    fn a_repeated_toggle_a_wrong_size_or_too_much_is_aborted_with_the_standards_code() {
        let code = |s: Step| match s {
            Step::Failed(a, Some(f)) => {
                assert_eq!(f.payload()[0], 0x80);
                assert_eq!(u32::from_le_bytes(f.payload()[4..8].try_into().unwrap()), a.code);
                assert!(!a.by_server);
                a.code
            }
            other => panic!("expected our abort, got {other:?}"),
        };
        // The toggle must alternate.
        let (mut t, _) = Transfer::upload(3, 0x1008, 0);
        sent(t.on_frame(&answer(3, [0x41, 0x08, 0x10, 0x00, 20, 0, 0, 0])));
        sent(t.on_frame(&answer(3, [0x00, 1, 2, 3, 4, 5, 6, 7])));
        assert_eq!(code(t.on_frame(&answer(3, [0x00, 1, 2, 3, 4, 5, 6, 7]))), ABORT_TOGGLE);
        assert_eq!(t.on_frame(&answer(3, [0x10, 1, 2, 3, 4, 5, 6, 7])), Step::Ignored, "over: nothing more");
        // The last segment must bring the announced size.
        let (mut t, _) = Transfer::upload(3, 0x1008, 0);
        sent(t.on_frame(&answer(3, [0x41, 0x08, 0x10, 0x00, 9, 0, 0, 0])));
        assert_eq!(code(t.on_frame(&answer(3, [0x01, 1, 2, 3, 4, 5, 6, 7]))), ABORT_LENGTH);
        // More than a transfer holds is refused before a segment is asked for.
        let (mut t, _) = Transfer::upload(3, 0x1008, 0);
        let huge = (MAX_SDO_BYTES as u32 + 1).to_le_bytes();
        assert_eq!(
            code(t.on_frame(&answer(3, [0x41, 0x08, 0x10, 0x00, huge[0], huge[1], huge[2], huge[3]]))),
            ABORT_MEMORY
        );
        // ... and without a size, when the segments pass it.
        let (mut t, _) = Transfer::upload(3, 0x1008, 0);
        sent(t.on_frame(&answer(3, [0x40, 0x08, 0x10, 0x00, 0, 0, 0, 0])));
        let mut toggle = 0u8;
        let mut result = None;
        for _ in 0..40 {
            match t.on_frame(&answer(3, [toggle, 1, 2, 3, 4, 5, 6, 7])) {
                Step::Send(_) => toggle ^= 0x10,
                other => {
                    result = Some(other);
                    break;
                }
            }
        }
        assert_eq!(code(result.expect("refused within 40 segments")), ABORT_MEMORY);
        // An answer for another object, or of the wrong kind.
        let (mut t, _) = Transfer::upload(3, 0x1008, 0);
        assert_eq!(code(t.on_frame(&answer(3, [0x4B, 0x09, 0x10, 0x00, 0, 0, 0, 0]))), ABORT_GENERAL);
        let (mut t, _) = Transfer::upload(3, 0x1008, 0);
        assert_eq!(code(t.on_frame(&answer(3, [0x60, 0x08, 0x10, 0x00, 0, 0, 0, 0]))), ABORT_COMMAND);
        // An SDO answer is 8 bytes.
        let (mut t, _) = Transfer::upload(3, 0x1008, 0);
        assert_eq!(code(t.on_frame(&CanFrame::new(0x583, &[0x4B, 0x08, 0x10]).unwrap())), ABORT_COMMAND);
    }

    #[test]
    fn an_expedited_download_says_its_size_and_ends_on_the_ack() {
        let (mut t, f) = Transfer::download(2, 0x6060, 0, &[8]).unwrap();
        assert_eq!(f.id, 0x602);
        assert_eq!(f.payload(), [0x2F, 0x60, 0x60, 0x00, 8, 0, 0, 0]);
        assert_eq!(t.on_frame(&answer(3, [0x60, 0x60, 0x60, 0, 0, 0, 0, 0])), Step::Ignored, "another node's");
        assert_eq!(t.on_frame(&answer(2, [0x60, 0x60, 0x60, 0, 0, 0, 0, 0])), Step::Done);
        let (_, f) = Transfer::download(2, 0x1600, 1, &0x6040_0010u32.to_le_bytes()).unwrap();
        assert_eq!(f.payload(), [0x23, 0x00, 0x16, 0x01, 0x10, 0x00, 0x40, 0x60]);
        let (_, f) = Transfer::download(2, 0x1017, 0, &100u16.to_le_bytes()).unwrap();
        assert_eq!(f.payload()[0], 0x2B);
        assert!(Transfer::download(2, 0x1017, 0, &[]).is_none());
        assert!(Transfer::download(2, 0x1017, 0, &[0; MAX_SDO_BYTES + 1]).is_none());
    }

    /// A segmented download of 10 bytes: initiate 0x21 with the size, a segment of 7
    /// (toggle 0), a last one of 3 (toggle 1, n = 4, c = 1), each acknowledged with its toggle.
    #[test]
    fn a_segmented_download_sends_seven_bytes_a_segment() {
        let data = *b"0123456789";
        let (mut t, f) = Transfer::download(4, 0x2000, 1, &data).unwrap();
        assert_eq!(f.payload(), [0x21, 0x00, 0x20, 0x01, 10, 0, 0, 0]);
        let seg = sent(t.on_frame(&answer(4, [0x60, 0x00, 0x20, 0x01, 0, 0, 0, 0])));
        assert_eq!(seg, [0x00, b'0', b'1', b'2', b'3', b'4', b'5', b'6']);
        let seg = sent(t.on_frame(&answer(4, [0x20, 0, 0, 0, 0, 0, 0, 0])));
        assert_eq!(seg, [0x10 | (4 << 1) | 1, b'7', b'8', b'9', 0, 0, 0, 0]);
        // The ack must carry the segment's toggle.
        let mut wrong = t;
        assert!(
            matches!(wrong.on_frame(&answer(4, [0x20, 0, 0, 0, 0, 0, 0, 0])), Step::Failed(a, _) if a.code == ABORT_TOGGLE)
        );
        assert_eq!(t.on_frame(&answer(4, [0x30, 0, 0, 0, 0, 0, 0, 0])), Step::Done);
    }

    #[test]
    fn a_servers_abort_and_a_timeout_are_named() {
        let (mut t, _) = Transfer::download(2, 0x60C2, 1, &[1]).unwrap();
        // An abort for another object is not this transfer's.
        assert_eq!(t.on_frame(&answer(2, [0x80, 0x61, 0x60, 0x00, 0x00, 0x00, 0x02, 0x06])), Step::Ignored);
        let s = t.on_frame(&answer(2, [0x80, 0xC2, 0x60, 0x01, 0x00, 0x00, 0x02, 0x06]));
        let Step::Failed(a, None) = s else { panic!("{s:?}") };
        assert_eq!((a.index, a.sub, a.code, a.by_server), (0x60C2, 1, 0x0602_0000, true));
        assert_eq!(a.to_string(), "SDO 0x60C2:1 aborted by the drive: object does not exist (0x06020000)");
        let (mut t, _) = Transfer::upload(2, 0x1018, 1);
        let (a, f) = t.timed_out();
        assert_eq!(a.to_string(), "SDO 0x1018:1 aborted: SDO timeout (0x05040000)");
        assert_eq!(f.payload(), [0x80, 0x18, 0x10, 0x01, 0x00, 0x00, 0x04, 0x05]);
        assert!(t.is_over());
        for (code, name) in [
            (0x0609_0011, "sub-index does not exist"),
            (0x0601_0002, "write of a read-only object"),
            (0x0604_0041, "object cannot be mapped"),
            (0x0604_0042, "mapping exceeds PDO length"),
            (0x0609_0030, "value out of range"),
            (0x0800_0022, "not in this device state"),
            (0x1234_5678, "unknown abort code"),
        ] {
            assert_eq!(abort_name(code), name);
        }
    }
}
