//! The classic CAN frame as the rest of the crate sees it, and the candump `-L` log line.
//!
//! [`CanFrame`] is a 12-byte `Copy` value that lives on the stack: an 11-bit standard
//! identifier, a length and eight data bytes. Extended (29-bit) identifiers and CAN FD are
//! not used by CiA 402 drives here and are rejected at the edges (socketcan backend,
//! candump parser). Nothing in this file allocates except [`CandumpLine`]'s `to_string`.

use std::fmt;

/// Largest 11-bit standard identifier.
pub const MAX_STD_ID: u16 = 0x7FF;

/// A classic CAN 2.0A frame: 11-bit id, 0 to 8 data bytes, optionally a remote request.
///
/// Invariants kept by the constructors: `id <= 0x7FF`, `len <= 8`, bytes past `len` are zero.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct CanFrame {
    /// 11-bit standard identifier (0..=0x7FF).
    pub id: u16,
    /// Number of data bytes, the DLC (0..=8).
    pub len: u8,
    /// Payload; bytes past `len` are zero.
    pub data: [u8; 8],
    /// Remote transmission request: no payload on the wire, `len` is the requested length.
    pub rtr: bool,
}

/// A frame that cannot be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The identifier does not fit 11 bits.
    #[error("CAN id {0:#x} is not an 11-bit standard id")]
    BadId(u32),
    /// More than 8 data bytes.
    #[error("{0} data bytes do not fit a classic CAN frame (at most 8)")]
    TooLong(usize),
}

impl CanFrame {
    /// A data frame with id `id` (11-bit) and up to 8 bytes of `data`.
    pub fn new(id: u16, data: &[u8]) -> Result<Self, FrameError> {
        if id > MAX_STD_ID {
            return Err(FrameError::BadId(u32::from(id)));
        }
        if data.len() > 8 {
            return Err(FrameError::TooLong(data.len()));
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Ok(CanFrame { id, len: data.len() as u8, data: d, rtr: false })
    }

    /// A data frame from a fixed-size array (length checked at compile time); `id` is masked to 11 bits.
    pub const fn fixed<const N: usize>(id: u16, bytes: [u8; N]) -> Self {
        const { assert!(N <= 8, "a classic CAN frame carries at most 8 bytes") };
        let mut d = [0u8; 8];
        let mut i = 0;
        while i < N {
            d[i] = bytes[i];
            i += 1;
        }
        CanFrame { id: id & MAX_STD_ID, len: N as u8, data: d, rtr: false }
    }

    /// A remote transmission request for `len` (0..=8) bytes.
    pub fn remote(id: u16, len: u8) -> Result<Self, FrameError> {
        if id > MAX_STD_ID {
            return Err(FrameError::BadId(u32::from(id)));
        }
        if len > 8 {
            return Err(FrameError::TooLong(usize::from(len)));
        }
        Ok(CanFrame { id, len, data: [0; 8], rtr: true })
    }

    /// The payload bytes (empty for a remote request).
    pub fn payload(&self) -> &[u8] {
        if self.rtr { &[] } else { &self.data[..usize::from(self.len.min(8))] }
    }

    /// Pack into two words (id | len << 16 | rtr << 24, data as little-endian u64) for atomic slots.
    pub(crate) fn to_words(self) -> (u32, u64) {
        let head = u32::from(self.id) | (u32::from(self.len) << 16) | (u32::from(self.rtr) << 24);
        (head, u64::from_le_bytes(self.data))
    }

    /// Inverse of [`CanFrame::to_words`].
    pub(crate) fn from_words(head: u32, data: u64) -> Self {
        CanFrame {
            id: (head & 0x7FF) as u16,
            len: ((head >> 16) & 0xFF).min(8) as u8,
            data: data.to_le_bytes(),
            rtr: (head >> 24) & 1 == 1,
        }
    }
}

/// Upper-case hex digit of the low nibble of `n`.
fn hex_digit(n: u8) -> char {
    char::from(b"0123456789ABCDEF"[usize::from(n & 0xF)])
}

impl fmt::Display for CanFrame {
    /// The candump compact form: `203#0F00E8030000`, `080#`, `123#R` or `123#R6`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:03X}#", self.id)?;
        if self.rtr {
            f.write_str("R")?;
            if self.len > 0 {
                fmt::Write::write_char(f, hex_digit(self.len))?;
            }
            return Ok(());
        }
        for b in self.payload() {
            fmt::Write::write_char(f, hex_digit(b >> 4))?;
            fmt::Write::write_char(f, hex_digit(*b))?;
        }
        Ok(())
    }
}

impl fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "CanFrame({self})")
    }
}

/// One line of a candump `-L` log: `(1700000000.123456) vcan0 203#0F00E8030000`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CandumpLine<'a> {
    /// Time stamp [us since the Unix epoch].
    pub ts_us: u64,
    /// Interface name, e.g. `vcan0`.
    pub iface: &'a str,
    /// The frame.
    pub frame: CanFrame,
}

/// A candump `-L` line that does not parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CandumpError {
    /// Not three fields `(timestamp) iface frame`.
    #[error("expected `(seconds.microseconds) interface id#data`")]
    Fields,
    /// The time stamp is not `(seconds.microseconds)` with six fraction digits.
    #[error("bad time stamp, expected (seconds.microseconds) with 6 fraction digits")]
    Timestamp,
    /// The id is not 3 hex digits (extended 8-digit ids and error frames are not supported).
    #[error("bad id, expected 3 hex digits of an 11-bit standard id")]
    Id,
    /// The data is not pairs of hex digits, `R` or `R` plus a length digit.
    #[error("bad data, expected up to 8 bytes as pairs of hex digits")]
    Data,
}

fn hex_val(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

impl<'a> CandumpLine<'a> {
    /// Parse a candump `-L` line (trailing whitespace and newline ignored).
    pub fn parse(line: &'a str) -> Result<Self, CandumpError> {
        let mut it = line.split_ascii_whitespace();
        let (ts, iface, fr) = match (it.next(), it.next(), it.next(), it.next()) {
            (Some(t), Some(i), Some(f), None) => (t, i, f),
            _ => return Err(CandumpError::Fields),
        };
        let ts = ts.strip_prefix('(').and_then(|t| t.strip_suffix(')')).ok_or(CandumpError::Timestamp)?;
        let (secs, micros) = ts.split_once('.').ok_or(CandumpError::Timestamp)?;
        let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
        if !digits(secs) || micros.len() != 6 || !digits(micros) {
            return Err(CandumpError::Timestamp);
        }
        let secs: u64 = secs.parse().map_err(|_| CandumpError::Timestamp)?;
        let micros: u64 = micros.parse().map_err(|_| CandumpError::Timestamp)?;
        let ts_us = secs.checked_mul(1_000_000).and_then(|s| s.checked_add(micros)).ok_or(CandumpError::Timestamp)?;

        let (id, data) = fr.split_once('#').ok_or(CandumpError::Id)?;
        if id.len() != 3 {
            return Err(CandumpError::Id);
        }
        let id = id.bytes().try_fold(0u16, |acc, c| hex_val(c).map(|v| acc << 4 | u16::from(v)));
        let id = id.filter(|&i| i <= MAX_STD_ID).ok_or(CandumpError::Id)?;
        let d = data.as_bytes();
        let frame = if let Some(rest) = d.strip_prefix(b"R") {
            let len = match rest {
                [] => 0,
                [c] => hex_val(*c).filter(|&v| v <= 8).ok_or(CandumpError::Data)?,
                _ => return Err(CandumpError::Data),
            };
            CanFrame::remote(id, len).map_err(|_| CandumpError::Data)?
        } else {
            if d.len() % 2 != 0 || d.len() > 16 {
                return Err(CandumpError::Data);
            }
            let mut bytes = [0u8; 8];
            for (i, pair) in d.chunks_exact(2).enumerate() {
                let hi = hex_val(pair[0]).ok_or(CandumpError::Data)?;
                let lo = hex_val(pair[1]).ok_or(CandumpError::Data)?;
                bytes[i] = hi << 4 | lo;
            }
            CanFrame::new(id, &bytes[..d.len() / 2]).map_err(|_| CandumpError::Data)?
        };
        Ok(CandumpLine { ts_us, iface, frame })
    }
}

impl fmt::Display for CandumpLine<'_> {
    /// `(1700000000.123456) vcan0 203#0F00E8030000`, without a newline.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "({:010}.{:06}) {} {}", self.ts_us / 1_000_000, self.ts_us % 1_000_000, self.iface, self.frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructors_keep_the_invariants() {
        let f = CanFrame::new(0x203, &[0x0F, 0x00]).unwrap();
        assert_eq!((f.id, f.len, f.data), (0x203, 2, [0x0F, 0, 0, 0, 0, 0, 0, 0]));
        assert_eq!(CanFrame::new(0x800, &[]), Err(FrameError::BadId(0x800)));
        assert_eq!(CanFrame::new(0x1, &[0; 9]), Err(FrameError::TooLong(9)));
        assert_eq!(CanFrame::fixed(0x080, []), CanFrame::new(0x080, &[]).unwrap());
        assert_eq!(CanFrame::remote(0x701, 9), Err(FrameError::TooLong(9)));
        assert_eq!(CanFrame::remote(0x701, 1).unwrap().payload(), &[] as &[u8]);
    }

    #[test]
    fn words_round_trip() {
        for f in [
            CanFrame::fixed(0x7FF, [1, 2, 3, 4, 5, 6, 7, 8]),
            CanFrame::fixed(0x000, []),
            CanFrame::remote(0x123, 6).unwrap(),
        ] {
            let (h, d) = f.to_words();
            assert_eq!(CanFrame::from_words(h, d), f);
        }
    }

    #[test]
    fn display_is_candump_compact() {
        assert_eq!(CanFrame::fixed(0x203, [0x0F, 0, 0xE8, 3, 0, 0]).to_string(), "203#0F00E8030000");
        assert_eq!(CanFrame::fixed(0x080, []).to_string(), "080#");
        assert_eq!(CanFrame::remote(0x123, 0).unwrap().to_string(), "123#R");
        assert_eq!(CanFrame::remote(0x123, 6).unwrap().to_string(), "123#R6");
    }
}
