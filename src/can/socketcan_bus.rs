//! The Linux SocketCAN backend over the `socketcan` crate: a raw CAN socket in
//! non-blocking mode with every error class enabled, behind [`CanBus`].
//!
//! Real-time rules: `send` and `try_recv` are one `write(2)` / `read(2)` each on a
//! non-blocking socket, with the frame on the stack; errors are mapped to `Copy`
//! [`BusError`]s from the errno (no allocation). ENOBUFS or EAGAIN on write (the
//! interface's transmit queue is full) is [`BusError::TxQueueFull`]; an error frame with
//! the bus-off class is [`BusError::BusOff`], any other error frame
//! [`BusError::ErrorFrame`] with its class bits.

use super::bus::{BusError, CanBus};
use super::frame::{CanFrame, MAX_STD_ID};
use socketcan::{EmbeddedFrame, Frame, Socket, SocketOptions, StandardId};
use std::io;

/// Error class bit of a bus-off error frame (linux/can/error.h `CAN_ERR_BUSOFF`).
pub const CAN_ERR_BUSOFF: u32 = 0x0000_0040;

/// A socketcan frame that has no [`CanFrame`] equivalent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ConvertError {
    /// A 29-bit extended identifier (CiA 402 drives here use 11-bit ids only).
    #[error("extended CAN id {0:#010x} is not supported")]
    Extended(u32),
    /// An error frame; the value is its error class bits.
    #[error("CAN error frame, error class {0:#x}")]
    ErrorFrame(u32),
}

impl From<CanFrame> for socketcan::CanFrame {
    fn from(f: CanFrame) -> Self {
        // CanFrame's invariants (id <= 0x7FF, len <= 8) make both constructors succeed.
        let id = StandardId::new(f.id & MAX_STD_ID).unwrap_or(StandardId::ZERO);
        let frame = if f.rtr {
            socketcan::CanFrame::new_remote(id, usize::from(f.len.min(8)))
        } else {
            socketcan::CanFrame::new(id, f.payload())
        };
        frame.unwrap_or_default()
    }
}

impl TryFrom<socketcan::CanFrame> for CanFrame {
    type Error = ConvertError;

    fn try_from(f: socketcan::CanFrame) -> Result<Self, ConvertError> {
        match f {
            // The class bits, and the controller's status byte (data[1]: error passive, ...)
            // in bits 16..24, so the kind can be named.
            socketcan::CanFrame::Error(e) => {
                let ctrl = u32::from(socketcan::EmbeddedFrame::data(&e).get(1).copied().unwrap_or(0));
                Err(ConvertError::ErrorFrame(e.error_bits() | ctrl << 16))
            }
            _ if f.is_extended() => Err(ConvertError::Extended(f.raw_id())),
            socketcan::CanFrame::Remote(r) => {
                CanFrame::remote(r.raw_id() as u16, r.dlc() as u8).map_err(|_| ConvertError::Extended(r.raw_id()))
            }
            socketcan::CanFrame::Data(d) => {
                CanFrame::new(d.raw_id() as u16, d.data()).map_err(|_| ConvertError::Extended(d.raw_id()))
            }
        }
    }
}

fn errno_error(e: &io::Error) -> BusError {
    match e.raw_os_error() {
        Some(libc::ENOBUFS | libc::EAGAIN) => BusError::TxQueueFull,
        // ENXIO: a send on a socket whose interface was deleted after bind (raw_sendmsg).
        Some(libc::ENODEV | libc::ENXIO) => BusError::NoSuchInterface,
        Some(libc::EAFNOSUPPORT) => BusError::NoCanSupport,
        Some(n) => BusError::Io(n),
        None => BusError::Io(libc::EIO),
    }
}

/// Whether this kernel can open a raw CAN socket at all (false: EAFNOSUPPORT).
pub fn kernel_supports_can() -> bool {
    // SAFETY: socket(2) takes plain integers and returns a new descriptor or -1; the
    // descriptor is closed right away and never used otherwise.
    let fd = unsafe { libc::socket(libc::AF_CAN, libc::SOCK_RAW | libc::SOCK_CLOEXEC, libc::CAN_RAW) };
    if fd < 0 {
        return io::Error::last_os_error().raw_os_error() != Some(libc::EAFNOSUPPORT);
    }
    // SAFETY: `fd` is a descriptor this function owns and has not shared.
    unsafe { libc::close(fd) };
    true
}

/// A raw CAN socket bound to one interface, non-blocking, error frames enabled.
#[derive(Debug)]
pub struct SocketCanBus {
    sock: socketcan::CanSocket,
}

impl SocketCanBus {
    /// Open `iface` (e.g. `can0`, `vcan0`); [`BusError::NoCanSupport`] on a kernel without CAN.
    pub fn open(iface: &str) -> Result<Self, BusError> {
        if !kernel_supports_can() {
            return Err(BusError::NoCanSupport);
        }
        let sock = socketcan::CanSocket::open(iface).map_err(|e| errno_error(&e))?;
        sock.set_nonblocking(true).map_err(|e| errno_error(&e))?;
        sock.set_error_filter_accept_all().map_err(|e| errno_error(&e))?;
        Ok(SocketCanBus { sock })
    }

    /// Receive only data and remote frames whose 11-bit id matches one of `filters`, each
    /// an `(id, mask)` pair: a frame passes when `frame_id & mask == id & mask`. Extended
    /// (29-bit) frames never pass. Error frames are not affected (they are always
    /// reported). An empty slice receives no frames at all; [`SocketCanBus::accept_all`]
    /// undoes any filter. Set-up only: this allocates.
    pub fn set_filters(&self, filters: &[(u16, u16)]) -> Result<(), BusError> {
        // The EFF flag in the mask (and clear in the id) excludes extended frames.
        let eff = libc::CAN_EFF_FLAG;
        let raw: Vec<socketcan::CanFilter> = filters
            .iter()
            .map(|&(id, mask)| {
                socketcan::CanFilter::new(u32::from(id & MAX_STD_ID), u32::from(mask & MAX_STD_ID) | eff)
            })
            .collect();
        if raw.is_empty() { self.sock.set_filter_drop_all() } else { self.sock.set_filters(&raw) }
            .map_err(|e| errno_error(&e))
    }

    /// Receive every frame again (the default after [`SocketCanBus::open`]).
    pub fn accept_all(&self) -> Result<(), BusError> {
        self.sock.set_filter_accept_all().map_err(|e| errno_error(&e))
    }
}

impl CanBus for SocketCanBus {
    fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        let frame = socketcan::CanFrame::from(*f);
        self.sock.write_frame(&frame).map_err(|e| errno_error(&e))
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        // Skip frames of no use here (extended ids), a bounded number per call.
        for _ in 0..64 {
            let frame = match self.sock.read_frame() {
                Ok(f) => f,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(errno_error(&e)),
            };
            match CanFrame::try_from(frame) {
                Ok(f) => return Ok(Some(f)),
                Err(ConvertError::ErrorFrame(bits)) if bits & CAN_ERR_BUSOFF != 0 => {
                    return Err(BusError::BusOff);
                }
                Err(ConvertError::ErrorFrame(bits)) => return Err(BusError::ErrorFrame(bits)),
                Err(ConvertError::Extended(_)) => continue,
            }
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_both_ways() {
        for f in [
            CanFrame::fixed(0x203, [0x0F, 0, 0xE8, 3, 0, 0]),
            CanFrame::fixed(0x080, []),
            CanFrame::fixed(0x7FF, [1, 2, 3, 4, 5, 6, 7, 8]),
            CanFrame::remote(0x701, 1).unwrap(),
        ] {
            let s = socketcan::CanFrame::from(f);
            assert_eq!(s.raw_id(), u32::from(f.id));
            assert_eq!(CanFrame::try_from(s), Ok(f));
        }
        let ext = socketcan::CanFrame::new(socketcan::ExtendedId::new(0x1234_5678).unwrap(), &[1]).unwrap();
        assert_eq!(CanFrame::try_from(ext), Err(ConvertError::Extended(0x1234_5678)));
        let err = socketcan::CanErrorFrame::new_error(CAN_ERR_BUSOFF, &[]).unwrap();
        assert_eq!(CanFrame::try_from(socketcan::CanFrame::from(err)), Err(ConvertError::ErrorFrame(0x40)));
    }

    #[test]
    fn errnos_map_to_bus_errors() {
        let e = |n| errno_error(&io::Error::from_raw_os_error(n));
        assert_eq!(e(libc::ENOBUFS), BusError::TxQueueFull);
        assert_eq!(e(libc::EAGAIN), BusError::TxQueueFull);
        assert_eq!(e(libc::ENODEV), BusError::NoSuchInterface);
        assert_eq!(e(libc::ENXIO), BusError::NoSuchInterface);
        assert_eq!(e(libc::EAFNOSUPPORT), BusError::NoCanSupport);
        assert_eq!(e(libc::ENETDOWN), BusError::Io(libc::ENETDOWN));
    }

    #[test]
    fn open_fails_with_a_clear_error_where_there_is_no_can() {
        // This machine's kernel has no AF_CAN; on one with CAN but no such interface: ENODEV.
        let r = SocketCanBus::open("nosuchcan0");
        if kernel_supports_can() {
            assert_eq!(r.unwrap_err(), BusError::NoSuchInterface);
        } else {
            assert_eq!(r.unwrap_err(), BusError::NoCanSupport);
        }
    }
}
