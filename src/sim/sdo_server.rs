//! The simulated drive's SDO server (CiA 301 section 7.2.4): requests on 0x600 + node,
//! answers on 0x580 + node, one transfer at a time, as a state machine from frames to frames
//! over a [`Dictionary`].
//!
//! Served: expedited and segmented upload (read) and download (write); the toggle bit of
//! every segment is checked; an initiate request while a segmented transfer is in progress
//! drops it and starts the new one; a client's abort ends the transfer without an answer.
//! Block transfers are not served. Aborts, by the standard's table:
//!
//! - 0x06020000 object does not exist, 0x06090011 sub-index does not exist;
//! - 0x06010002 write of a read-only (or const) object, 0x06010001 read of a write-only one;
//! - 0x06070010 length does not match the object's data type (an expedited or announced
//!   size, or the bytes a segmented download brought);
//! - whatever the dictionary's write refuses with (value out of range 0x06090030, object
//!   cannot be mapped 0x06040041, mapping exceeds PDO length 0x06040042, not in this
//!   device state 0x08000022, ...), and what [`Dictionary::refused`] says for every access
//!   to an index (an injected 0x08000020);
//! - 0x05030000 toggle bit not alternated; 0x05040001 a command specifier that is unknown,
//!   a block transfer, or a segment without a transfer in progress (or of the other
//!   direction); 0x05040005 a segmented download of more than [`MAX_VALUE`] bytes.
//!
//! Frames that are not 8 bytes long, and remote requests, are ignored (an SDO frame is
//! always 8 bytes). Bounded: a transfer holds at most [`MAX_VALUE`] bytes; nothing is
//! allocated.

use super::od::{ObjectDef, find};
use crate::can::CanFrame;
use crate::can::cia402::{SDO_RX_BASE, SDO_TX_BASE};
use crate::can::sdo::{ABORT_COMMAND, ABORT_LENGTH, ABORT_MEMORY, ABORT_READ_ONLY, ABORT_TOGGLE, ABORT_WRITE_ONLY};

/// Most bytes one transfer holds either way (the device name has 37).
pub const MAX_VALUE: usize = 64;

/// What the SDO server reads and writes: the objects of one drive.
pub trait Dictionary {
    /// The object `index:sub`, or the abort (0x06020000, 0x06090011); the drive's table by default.
    fn object(&self, index: u16, sub: u8) -> Result<ObjectDef, u32> {
        find(index, sub).copied()
    }

    /// An abort for every access to `index`, if one is forced (an injected fault).
    fn refused(&self, _index: u16) -> Option<u32> {
        None
    }

    /// The value of readable object `o` into `buf`, little-endian: its length \[bytes\].
    fn read(&self, o: &ObjectDef, buf: &mut [u8; MAX_VALUE]) -> usize;

    /// Write `data` (the object's size) to writable object `o`, or refuse with an abort
    /// code; frames the write causes (an EMCY) go to `out`.
    fn write(&mut self, o: &ObjectDef, data: &[u8], out: &mut dyn FnMut(CanFrame)) -> Result<(), u32>;
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Idle,
    /// Segments of `buf[pos..len]` are going out.
    Upload,
    /// Segments are coming into `buf[..len]`.
    Download,
}

/// One drive's SDO server: the transfer in progress, if any.
#[derive(Debug, Clone, Copy)]
pub struct SdoServer {
    phase: Phase,
    index: u16,
    sub: u8,
    toggle: bool,
    /// A download's announced size.
    size: Option<usize>,
    buf: [u8; MAX_VALUE],
    len: usize,
    pos: usize,
}

impl Default for SdoServer {
    fn default() -> Self {
        SdoServer {
            phase: Phase::Idle,
            index: 0,
            sub: 0,
            toggle: false,
            size: None,
            buf: [0; MAX_VALUE],
            len: 0,
            pos: 0,
        }
    }
}

fn answer(node: u8, b: [u8; 8]) -> CanFrame {
    CanFrame::fixed(SDO_TX_BASE + u16::from(node), b)
}

fn with_object(cs: u8, index: u16, sub: u8, tail: [u8; 4]) -> [u8; 8] {
    let i = index.to_le_bytes();
    [cs, i[0], i[1], sub, tail[0], tail[1], tail[2], tail[3]]
}

impl SdoServer {
    /// True while a segmented transfer is in progress.
    pub fn busy(&self) -> bool {
        self.phase != Phase::Idle
    }

    /// Drop any transfer in progress (NMT reset).
    pub fn reset(&mut self) {
        self.phase = Phase::Idle;
    }

    fn abort(&mut self, node: u8, index: u16, sub: u8, code: u32) -> CanFrame {
        self.phase = Phase::Idle;
        answer(node, with_object(0x80, index, sub, code.to_le_bytes()))
    }

    /// One frame on 0x600 + `node` (others are ignored): the answer, if any, goes to
    /// `out` after what the dictionary's write sends.
    pub fn on_request(&mut self, node: u8, f: &CanFrame, dict: &mut impl Dictionary, out: &mut dyn FnMut(CanFrame)) {
        if f.rtr || f.id != SDO_RX_BASE + u16::from(node) {
            return;
        }
        let Ok(b) = <[u8; 8]>::try_from(f.payload()) else { return };
        let (index, sub) = (u16::from_le_bytes([b[1], b[2]]), b[3]);
        let reply = match b[0] >> 5 {
            1 => self.initiate_download(node, index, sub, b, dict, out),
            2 => self.initiate_upload(node, index, sub, &*dict),
            0 => self.download_segment(node, b, dict, out),
            3 => self.upload_segment(node, b, &*dict),
            4 => {
                self.phase = Phase::Idle;
                None
            }
            // 5, 6: block upload, block download; 7: none.
            _ => Some(self.abort(node, index, sub, ABORT_COMMAND)),
        };
        if let Some(r) = reply {
            out(r);
        }
    }

    /// The object and the access checks common to both directions.
    fn checked(&self, index: u16, sub: u8, write: bool, dict: &impl Dictionary) -> Result<ObjectDef, u32> {
        if let Some(code) = dict.refused(index) {
            return Err(code);
        }
        let o = dict.object(index, sub)?;
        match (write, o.access.writable(), o.access.readable()) {
            (true, false, _) => Err(ABORT_READ_ONLY),
            (false, _, false) => Err(ABORT_WRITE_ONLY),
            _ => Ok(o),
        }
    }

    fn initiate_upload(&mut self, node: u8, index: u16, sub: u8, dict: &impl Dictionary) -> Option<CanFrame> {
        self.phase = Phase::Idle;
        let o = match self.checked(index, sub, false, dict) {
            Ok(o) => o,
            Err(code) => return Some(self.abort(node, index, sub, code)),
        };
        let n = dict.read(&o, &mut self.buf).min(MAX_VALUE);
        if (1..=4).contains(&n) {
            // Expedited, size indicated: 0x43 | (4 - n) << 2.
            let mut tail = [0u8; 4];
            tail[..n].copy_from_slice(&self.buf[..n]);
            return Some(answer(node, with_object(0x43 | (((4 - n) as u8) << 2), index, sub, tail)));
        }
        // Segmented, size indicated.
        (self.phase, self.index, self.sub, self.toggle, self.len, self.pos) = (Phase::Upload, index, sub, false, n, 0);
        Some(answer(node, with_object(0x41, index, sub, (n as u32).to_le_bytes())))
    }

    fn upload_segment(&mut self, node: u8, b: [u8; 8], dict: &impl Dictionary) -> Option<CanFrame> {
        let (index, sub) = (self.index, self.sub);
        if self.phase != Phase::Upload {
            let (i, s) = if self.phase == Phase::Idle { (0, 0) } else { (index, sub) };
            return Some(self.abort(node, i, s, ABORT_COMMAND));
        }
        if (b[0] & 0x10 != 0) != self.toggle {
            return Some(self.abort(node, index, sub, ABORT_TOGGLE));
        }
        if let Some(code) = dict.refused(index) {
            return Some(self.abort(node, index, sub, code));
        }
        let rest = &self.buf[self.pos..self.len];
        let n = rest.len().min(7);
        let last = n == rest.len();
        let mut seg = [0u8; 8];
        seg[0] = (u8::from(self.toggle) << 4) | (((7 - n) as u8) << 1) | u8::from(last);
        seg[1..1 + n].copy_from_slice(&rest[..n]);
        self.pos += n;
        self.toggle = !self.toggle;
        if last {
            self.phase = Phase::Idle;
        }
        Some(answer(node, seg))
    }

    fn initiate_download(
        &mut self,
        node: u8,
        index: u16,
        sub: u8,
        b: [u8; 8],
        dict: &mut impl Dictionary,
        out: &mut dyn FnMut(CanFrame),
    ) -> Option<CanFrame> {
        self.phase = Phase::Idle;
        let o = match self.checked(index, sub, true, &*dict) {
            Ok(o) => o,
            Err(code) => return Some(self.abort(node, index, sub, code)),
        };
        let (expedited, sized) = (b[0] & 0x02 != 0, b[0] & 0x01 != 0);
        let fixed = o.ty.size();
        if expedited {
            // Unsized: the object's size (at most the 4 bytes the frame carries).
            let n = if sized { 4 - usize::from((b[0] >> 2) & 0x03) } else { fixed.unwrap_or(4).min(4) };
            if fixed.is_some_and(|s| s != n) {
                return Some(self.abort(node, index, sub, ABORT_LENGTH));
            }
            return Some(match dict.write(&o, &b[4..4 + n], out) {
                Ok(()) => answer(node, with_object(0x60, index, sub, [0; 4])),
                Err(code) => self.abort(node, index, sub, code),
            });
        }
        let size = sized.then(|| u32::from_le_bytes([b[4], b[5], b[6], b[7]]) as usize);
        if let (Some(s), Some(f)) = (size, fixed) {
            if s != f {
                return Some(self.abort(node, index, sub, ABORT_LENGTH));
            }
        }
        if size.is_some_and(|s| s > MAX_VALUE) {
            return Some(self.abort(node, index, sub, ABORT_MEMORY));
        }
        (self.phase, self.index, self.sub, self.toggle, self.size, self.len) =
            (Phase::Download, index, sub, false, size, 0);
        Some(answer(node, with_object(0x60, index, sub, [0; 4])))
    }

    fn download_segment(
        &mut self,
        node: u8,
        b: [u8; 8],
        dict: &mut impl Dictionary,
        out: &mut dyn FnMut(CanFrame),
    ) -> Option<CanFrame> {
        let (index, sub) = (self.index, self.sub);
        if self.phase != Phase::Download {
            let (i, s) = if self.phase == Phase::Idle { (0, 0) } else { (index, sub) };
            return Some(self.abort(node, i, s, ABORT_COMMAND));
        }
        let toggle = b[0] & 0x10 != 0;
        if toggle != self.toggle {
            return Some(self.abort(node, index, sub, ABORT_TOGGLE));
        }
        if let Some(code) = dict.refused(index) {
            return Some(self.abort(node, index, sub, code));
        }
        let n = 7 - usize::from((b[0] >> 1) & 0x07);
        if self.len + n > MAX_VALUE {
            return Some(self.abort(node, index, sub, ABORT_MEMORY));
        }
        self.buf[self.len..self.len + n].copy_from_slice(&b[1..1 + n]);
        self.len += n;
        if self.size.is_some_and(|s| self.len > s) {
            return Some(self.abort(node, index, sub, ABORT_LENGTH));
        }
        let ack = answer(node, [0x20 | (u8::from(toggle) << 4), 0, 0, 0, 0, 0, 0, 0]);
        self.toggle = !self.toggle;
        if b[0] & 0x01 == 0 {
            return Some(ack);
        }
        // The last segment: the whole value, its length checked, then written.
        self.phase = Phase::Idle;
        let o = match dict.object(index, sub) {
            Ok(o) => o,
            Err(code) => return Some(self.abort(node, index, sub, code)),
        };
        if self.size.is_some_and(|s| s != self.len) || o.ty.size().is_some_and(|s| s != self.len) {
            return Some(self.abort(node, index, sub, ABORT_LENGTH));
        }
        let data = self.buf;
        Some(match dict.write(&o, &data[..self.len], out) {
            Ok(()) => ack,
            Err(code) => self.abort(node, index, sub, code),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::od::{Access, PdoDir};
    use super::*;
    use crate::can::od::DataType;
    use crate::can::sdo::{ABORT_NO_OBJECT, ABORT_NO_SUBINDEX, ABORT_VALUE_RANGE};
    use crate::can::sdo::{Step, Transfer};

    /// A dictionary of four objects: 0x2000:0 u16 rw (below 0x100), 0x2001:0 a 12-byte
    /// string rw, 0x2002:0 u32 wo, 0x2003:0 u8 ro = 7; index 0x2004 refused with 0x08000020.
    struct Test {
        word: u16,
        text: [u8; 12],
        wo: u32,
    }

    const TABLE: &[ObjectDef] = &[
        ObjectDef { index: 0x2000, sub: 0, ty: DataType::U16, access: Access::Rw, pdo: Some(PdoDir::Rx) },
        ObjectDef { index: 0x2001, sub: 0, ty: DataType::VisibleString, access: Access::Rw, pdo: None },
        ObjectDef { index: 0x2002, sub: 0, ty: DataType::U32, access: Access::Wo, pdo: None },
        ObjectDef { index: 0x2003, sub: 0, ty: DataType::U8, access: Access::Ro, pdo: None },
        ObjectDef { index: 0x2004, sub: 0, ty: DataType::U8, access: Access::Rw, pdo: None },
    ];

    impl Dictionary for Test {
        fn object(&self, index: u16, sub: u8) -> Result<ObjectDef, u32> {
            super::super::od::find_in(TABLE, index, sub).copied()
        }
        fn refused(&self, index: u16) -> Option<u32> {
            (index == 0x2004).then_some(0x0800_0020)
        }
        fn read(&self, o: &ObjectDef, buf: &mut [u8; MAX_VALUE]) -> usize {
            match o.index {
                0x2000 => {
                    buf[..2].copy_from_slice(&self.word.to_le_bytes());
                    2
                }
                0x2001 => {
                    buf[..12].copy_from_slice(&self.text);
                    12
                }
                _ => {
                    buf[0] = 7;
                    1
                }
            }
        }
        fn write(&mut self, o: &ObjectDef, data: &[u8], _out: &mut dyn FnMut(CanFrame)) -> Result<(), u32> {
            match o.index {
                0x2000 => {
                    let v = u16::from_le_bytes([data[0], data[1]]);
                    if v >= 0x100 {
                        return Err(ABORT_VALUE_RANGE);
                    }
                    self.word = v;
                }
                0x2001 if data.len() == 12 => self.text.copy_from_slice(data),
                0x2001 => return Err(ABORT_LENGTH),
                _ => self.wo = u32::from_le_bytes([data[0], data[1], data[2], data[3]]),
            }
            Ok(())
        }
    }

    fn dict() -> Test {
        Test { word: 0x42, text: *b"tendon-drive", wo: 0 }
    }

    /// Hand `req` to the server of node 5; its answers.
    fn ask(s: &mut SdoServer, d: &mut Test, req: [u8; 8]) -> Vec<[u8; 8]> {
        let mut got = Vec::new();
        s.on_request(5, &CanFrame::fixed(0x605, req), d, &mut |f| {
            assert_eq!(f.id, 0x585);
            got.push(f.payload().try_into().unwrap());
        });
        got
    }

    fn abort_code(a: &[[u8; 8]]) -> u32 {
        assert_eq!(a.len(), 1, "{a:02X?}");
        assert_eq!(a[0][0], 0x80, "{a:02X?}");
        u32::from_le_bytes(a[0][4..8].try_into().unwrap())
    }

    /// Run the master's client `t` against the server to its end.
    fn run(s: &mut SdoServer, d: &mut Test, mut t: Transfer, first: CanFrame) -> (Transfer, Step) {
        let mut req = first;
        for _ in 0..100 {
            let mut answers = Vec::new();
            s.on_request(5, &req, d, &mut |f| answers.push(f));
            assert_eq!(answers.len(), 1);
            match t.on_frame(&answers[0]) {
                Step::Send(f) => req = f,
                end => return (t, end),
            }
        }
        panic!("no end in 100 frames");
    }

    #[test]
    fn expedited_upload_and_download_with_the_size_indicated() {
        let (mut s, mut d) = (SdoServer::default(), dict());
        assert_eq!(ask(&mut s, &mut d, [0x40, 0x00, 0x20, 0, 0, 0, 0, 0]), [[0x4B, 0x00, 0x20, 0, 0x42, 0, 0, 0]]);
        assert_eq!(ask(&mut s, &mut d, [0x40, 0x03, 0x20, 0, 0, 0, 0, 0]), [[0x4F, 0x03, 0x20, 0, 7, 0, 0, 0]]);
        assert_eq!(ask(&mut s, &mut d, [0x2B, 0x00, 0x20, 0, 0x11, 0, 0, 0]), [[0x60, 0x00, 0x20, 0, 0, 0, 0, 0]]);
        assert_eq!(d.word, 0x11);
        // Unsized expedited: the object's two bytes.
        ask(&mut s, &mut d, [0x22, 0x00, 0x20, 0, 0x12, 0, 0xAA, 0xAA]);
        assert_eq!(d.word, 0x12);
        // The master's own client, both ways.
        let (t, f) = Transfer::upload(5, 0x2000, 0);
        let (t, end) = run(&mut s, &mut d, t, f);
        assert_eq!((end, t.data().as_u32()), (Step::Done, 0x12));
        let (t, f) = Transfer::download(5, 0x2002, 0, &0xDEAD_BEEFu32.to_le_bytes()).unwrap();
        assert_eq!(run(&mut s, &mut d, t, f).1, Step::Done);
        assert_eq!(d.wo, 0xDEAD_BEEF);
    }

    #[test]
    fn segmented_upload_and_download_with_the_masters_client() {
        let (mut s, mut d) = (SdoServer::default(), dict());
        let (t, f) = Transfer::upload(5, 0x2001, 0);
        let (t, end) = run(&mut s, &mut d, t, f);
        assert_eq!((end, t.data().as_slice()), (Step::Done, &b"tendon-drive"[..]));
        assert!(!s.busy());
        let (t, f) = Transfer::download(5, 0x2001, 0, b"catheter-one").unwrap();
        assert_eq!(run(&mut s, &mut d, t, f).1, Step::Done);
        assert_eq!(&d.text, b"catheter-one");
        // A segmented download to a 2-byte object (allowed), and one of the wrong length.
        let seg = |s: &mut SdoServer, d: &mut Test, init: [u8; 8], segs: &[[u8; 8]]| {
            let mut last = ask(s, d, init);
            for g in segs {
                last = ask(s, d, *g);
            }
            last
        };
        let r = seg(&mut s, &mut d, [0x21, 0x00, 0x20, 0, 2, 0, 0, 0], &[[0x0B, 0x33, 0, 0, 0, 0, 0, 0]]);
        assert_eq!((r, d.word), (vec![[0x20, 0, 0, 0, 0, 0, 0, 0]], 0x33));
        let r = seg(&mut s, &mut d, [0x20, 0x00, 0x20, 0, 0, 0, 0, 0], &[[0x09, 1, 2, 3, 0, 0, 0, 0]]);
        assert_eq!(abort_code(&r), ABORT_LENGTH, "3 bytes to a u16");
        assert_eq!(abort_code(&ask(&mut s, &mut d, [0x21, 0x00, 0x20, 0, 4, 0, 0, 0])), ABORT_LENGTH, "announced 4");
        let r = seg(
            &mut s,
            &mut d,
            [0x21, 0x01, 0x20, 0, 12, 0, 0, 0],
            &[[0x00, 1, 2, 3, 4, 5, 6, 7], [0x1D, 8, 0, 0, 0, 0, 0, 0]],
        );
        assert_eq!(abort_code(&r), ABORT_LENGTH, "8 of the 12 announced");
        // More than the server holds.
        assert_eq!(abort_code(&ask(&mut s, &mut d, [0x21, 0x01, 0x20, 0, 65, 0, 0, 0])), ABORT_MEMORY);
        ask(&mut s, &mut d, [0x20, 0x01, 0x20, 0, 0, 0, 0, 0]);
        let mut toggle = 0u8;
        for _ in 0..9 {
            assert_eq!(ask(&mut s, &mut d, [toggle, 1, 2, 3, 4, 5, 6, 7]), [[0x20 | toggle, 0, 0, 0, 0, 0, 0, 0]]);
            toggle ^= 0x10;
        }
        let r = ask(&mut s, &mut d, [toggle, 1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(abort_code(&r), ABORT_MEMORY, "70 bytes > 64");
    }

    #[test]
    fn the_toggle_must_alternate_and_a_new_initiate_restarts() {
        let (mut s, mut d) = (SdoServer::default(), dict());
        assert_eq!(ask(&mut s, &mut d, [0x40, 0x01, 0x20, 0, 0, 0, 0, 0]), [[0x41, 0x01, 0x20, 0, 12, 0, 0, 0]]);
        assert_eq!(ask(&mut s, &mut d, [0x60, 0, 0, 0, 0, 0, 0, 0])[0][..3], [0x00, b't', b'e']);
        assert_eq!(abort_code(&ask(&mut s, &mut d, [0x60, 0, 0, 0, 0, 0, 0, 0])), ABORT_TOGGLE);
        assert!(!s.busy(), "an abort ends the transfer");
        // Restart mid-transfer: the new initiate's answer, then its segments from the start.
        ask(&mut s, &mut d, [0x40, 0x01, 0x20, 0, 0, 0, 0, 0]);
        ask(&mut s, &mut d, [0x60, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(ask(&mut s, &mut d, [0x40, 0x01, 0x20, 0, 0, 0, 0, 0]), [[0x41, 0x01, 0x20, 0, 12, 0, 0, 0]]);
        assert_eq!(ask(&mut s, &mut d, [0x60, 0, 0, 0, 0, 0, 0, 0])[0][..3], [0x00, b't', b'e']);
        // A download segment's toggle too.
        ask(&mut s, &mut d, [0x21, 0x01, 0x20, 0, 12, 0, 0, 0]);
        assert_eq!(ask(&mut s, &mut d, [0x00, 1, 2, 3, 4, 5, 6, 7]), [[0x20, 0, 0, 0, 0, 0, 0, 0]]);
        assert_eq!(abort_code(&ask(&mut s, &mut d, [0x00, 1, 2, 3, 4, 5, 6, 7])), ABORT_TOGGLE);
        // A client's abort ends a transfer without an answer.
        ask(&mut s, &mut d, [0x40, 0x01, 0x20, 0, 0, 0, 0, 0]);
        assert!(s.busy());
        assert!(ask(&mut s, &mut d, [0x80, 0x01, 0x20, 0, 0, 0, 0x04, 0x05]).is_empty());
        assert!(!s.busy());
    }

    #[test]
    fn every_abort_has_the_standards_code() {
        let (mut s, mut d) = (SdoServer::default(), dict());
        let mut code = |req| abort_code(&ask(&mut s, &mut d, req));
        assert_eq!(code([0x40, 0x00, 0x30, 0, 0, 0, 0, 0]), ABORT_NO_OBJECT);
        assert_eq!(code([0x40, 0x00, 0x20, 1, 0, 0, 0, 0]), ABORT_NO_SUBINDEX);
        assert_eq!(code([0x2F, 0x03, 0x20, 0, 1, 0, 0, 0]), ABORT_READ_ONLY);
        assert_eq!(code([0x40, 0x02, 0x20, 0, 0, 0, 0, 0]), ABORT_WRITE_ONLY);
        assert_eq!(code([0x2F, 0x00, 0x20, 0, 1, 0, 0, 0]), ABORT_LENGTH, "1 byte to a u16");
        assert_eq!(code([0x23, 0x00, 0x20, 0, 1, 0, 0, 0]), ABORT_LENGTH, "4 bytes to a u16");
        assert_eq!(code([0x2B, 0x00, 0x20, 0, 0x00, 0x01, 0, 0]), ABORT_VALUE_RANGE, "the dictionary's own");
        assert_eq!(code([0x40, 0x04, 0x20, 0, 0, 0, 0, 0]), 0x0800_0020, "refused: read");
        assert_eq!(code([0x2F, 0x04, 0x20, 0, 1, 0, 0, 0]), 0x0800_0020, "refused: write");
        assert_eq!(code([0x60, 0, 0, 0, 0, 0, 0, 0]), ABORT_COMMAND, "an upload segment with none in progress");
        assert_eq!(code([0x00, 0, 0, 0, 0, 0, 0, 0]), ABORT_COMMAND, "a download segment with none in progress");
        assert_eq!(code([0xC0, 0x00, 0x20, 0, 0, 0, 0, 0]), ABORT_COMMAND, "block download");
        assert_eq!(code([0xA0, 0x00, 0x20, 0, 0, 0, 0, 0]), ABORT_COMMAND, "block upload");
        assert_eq!(code([0xE0, 0x00, 0x20, 0, 0, 0, 0, 0]), ABORT_COMMAND);
        // The abort names the object.
        let r = ask(&mut s, &mut d, [0x40, 0x00, 0x20, 1, 0, 0, 0, 0]);
        assert_eq!(r[0][..4], [0x80, 0x00, 0x20, 1]);
        // Not 8 bytes, a remote request, another node's: no answer.
        let mut got = 0;
        for f in [
            CanFrame::new(0x605, &[0x40, 0x00, 0x20]).unwrap(),
            CanFrame::remote(0x605, 8).unwrap(),
            CanFrame::fixed(0x606, [0x40, 0x00, 0x20, 0, 0, 0, 0, 0]),
        ] {
            s.on_request(5, &f, &mut d, &mut |_| got += 1);
        }
        assert_eq!(got, 0);
    }
}
