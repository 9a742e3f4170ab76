//! The one bus trait every backend implements, its `Copy` error, and [`LoggedBus`], a
//! wrapper that logs every frame in candump `-L` format without touching the hot path.
//!
//! Real-time rules: [`CanBus::send`] and [`CanBus::try_recv`] never block and never
//! allocate. [`LoggedBus`] only pushes a 24-byte record into a fixed ring per frame; a
//! writer thread formats and writes the file. A full ring counts a dropped record.

use super::frame::{CanFrame, CandumpLine};
use std::io::{self, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// A bus failure, small and `Copy` so the real-time thread can pass it on freely.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum BusError {
    /// The transmit queue is full (ENOBUFS / EAGAIN on write): the frame was not sent.
    #[error("CAN transmit queue full")]
    TxQueueFull,
    /// The controller went bus-off.
    #[error("CAN controller is bus-off")]
    BusOff,
    /// An error frame was received; the value is its error class bits (linux/can/error.h).
    #[error("CAN error frame, error class {0:#x}")]
    ErrorFrame(u32),
    /// Any other operating system error (errno).
    #[error("CAN I/O error: {}", io::Error::from_raw_os_error(*.0))]
    Io(i32),
    /// The bus is closed.
    #[error("CAN bus closed")]
    Closed,
    /// The kernel has no SocketCAN (socket(AF_CAN) fails with EAFNOSUPPORT).
    #[error("this kernel has no CAN support: socket(AF_CAN) fails with EAFNOSUPPORT; use the virtual bus")]
    NoCanSupport,
    /// No CAN interface of that name (ENODEV).
    #[error("no such CAN interface (is it up? e.g. `ip link add dev vcan0 type vcan`)")]
    NoSuchInterface,
}

/// Error class bits of an error frame (linux/can/error.h): lost arbitration, controller
/// problems (its status in bits 16..24 here), protocol violation, transceiver, no ACK, bus-off.
const CAN_ERR_CRTL: u32 = 0x04;
const CAN_ERR_PROT: u32 = 0x08;
const CAN_ERR_ACK: u32 = 0x20;
const CAN_ERR_BUSOFF: u32 = 0x40;
/// The controller status bits of data\[1\]: RX or TX error passive (here in bits 16..24).
const CAN_ERR_CRTL_PASSIVE: u32 = (0x10 | 0x20) << 16;

impl BusError {
    /// The kind telemetry names: `"bus_off"`, `"error_passive"`, `"no_ack"`, `"protocol"`,
    /// `"tx_queue_full"`, `"controller"` (another controller problem), `"io"`, `"closed"`, ...
    pub fn kind(&self) -> &'static str {
        match *self {
            BusError::TxQueueFull => "tx_queue_full",
            BusError::BusOff => "bus_off",
            BusError::ErrorFrame(c) if c & CAN_ERR_BUSOFF != 0 => "bus_off",
            BusError::ErrorFrame(c) if c & CAN_ERR_CRTL != 0 && c & CAN_ERR_CRTL_PASSIVE != 0 => "error_passive",
            BusError::ErrorFrame(c) if c & CAN_ERR_ACK != 0 => "no_ack",
            BusError::ErrorFrame(c) if c & CAN_ERR_PROT != 0 => "protocol",
            BusError::ErrorFrame(c) if c & CAN_ERR_CRTL != 0 => "controller",
            BusError::ErrorFrame(_) => "error_frame",
            BusError::Io(_) => "io",
            BusError::Closed => "closed",
            BusError::NoCanSupport => "no_can_support",
            BusError::NoSuchInterface => "no_such_interface",
        }
    }

    /// Pack into a non-zero word (tag << 32 | payload) for an atomic cell.
    pub(crate) fn to_bits(self) -> u64 {
        let (tag, payload): (u64, u32) = match self {
            BusError::TxQueueFull => (1, 0),
            BusError::BusOff => (2, 0),
            BusError::ErrorFrame(c) => (3, c),
            BusError::Io(e) => (4, e as u32),
            BusError::Closed => (5, 0),
            BusError::NoCanSupport => (6, 0),
            BusError::NoSuchInterface => (7, 0),
        };
        tag << 32 | u64::from(payload)
    }

    /// Inverse of [`BusError::to_bits`] (ignores bits 40 and up); `None` for 0.
    pub(crate) fn from_bits(bits: u64) -> Option<Self> {
        let payload = bits as u32;
        Some(match (bits >> 32) & 0xFF {
            1 => BusError::TxQueueFull,
            2 => BusError::BusOff,
            3 => BusError::ErrorFrame(payload),
            4 => BusError::Io(payload as i32),
            5 => BusError::Closed,
            6 => BusError::NoCanSupport,
            7 => BusError::NoSuchInterface,
            _ => return None,
        })
    }
}

/// The bus indices of a [`CanBus::route`] mask, lowest first (no allocation).
pub fn buses_of(mut mask: u32) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let b = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            b
        })
    })
}

/// A CAN bus as the real-time thread sees it: non-blocking, allocation-free send and receive.
pub trait CanBus: Send {
    /// Queue one frame for transmission; never blocks (a full queue is [`BusError::TxQueueFull`]).
    fn send(&mut self, f: &CanFrame) -> Result<(), BusError>;
    /// The next received frame, `Ok(None)` when none is waiting; never blocks.
    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError>;

    /// How many buses this handle spans: 1 for a single bus, more for a
    /// [`MultiBus`](super::MultiBus).
    fn bus_count(&self) -> usize {
        1
    }
    /// The buses [`CanBus::send`] puts `f` on, as a bit mask (bit b = bus b).
    fn route(&self, _f: &CanFrame) -> u32 {
        1
    }
    /// Queue `f` on bus `bus` alone (a single bus ignores the index).
    fn send_on(&mut self, _bus: usize, f: &CanFrame) -> Result<(), BusError> {
        self.send(f)
    }
    /// The next received frame with the index of the bus it came from.
    fn try_recv_on(&mut self) -> Result<Option<(usize, CanFrame)>, BusError> {
        Ok(self.try_recv()?.map(|f| (0, f)))
    }
}

impl<B: CanBus + ?Sized> CanBus for Box<B> {
    fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        (**self).send(f)
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        (**self).try_recv()
    }
    fn bus_count(&self) -> usize {
        (**self).bus_count()
    }
    fn route(&self, f: &CanFrame) -> u32 {
        (**self).route(f)
    }
    fn send_on(&mut self, bus: usize, f: &CanFrame) -> Result<(), BusError> {
        (**self).send_on(bus, f)
    }
    fn try_recv_on(&mut self) -> Result<Option<(usize, CanFrame)>, BusError> {
        (**self).try_recv_on()
    }
}

impl<B: CanBus + ?Sized> CanBus for &mut B {
    fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        (**self).send(f)
    }
    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        (**self).try_recv()
    }
    fn bus_count(&self) -> usize {
        (**self).bus_count()
    }
    fn route(&self, f: &CanFrame) -> u32 {
        (**self).route(f)
    }
    fn send_on(&mut self, bus: usize, f: &CanFrame) -> Result<(), BusError> {
        (**self).send_on(bus, f)
    }
    fn try_recv_on(&mut self) -> Result<Option<(usize, CanFrame)>, BusError> {
        (**self).try_recv_on()
    }
}

/// Which way a logged frame went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Sent by this node.
    Tx,
    /// Received by this node.
    Rx,
}

/// One logged frame: time stamp [us since the Unix epoch], direction, bus, frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LogRecord {
    /// Time stamp [us since the Unix epoch].
    pub ts_us: u64,
    /// Sent or received.
    pub dir: Direction,
    /// Index of the bus it went on (0 for a single bus).
    pub bus: u8,
    /// The frame.
    pub frame: CanFrame,
}

/// One ring slot: three words, written and read with relaxed atomics (ordered by head/tail).
#[derive(Default)]
struct Slot {
    ts: AtomicU64,
    head: AtomicU64,
    data: AtomicU64,
}

/// A fixed-capacity single-producer single-consumer ring of [`LogRecord`]s (no unsafe code).
struct LogRing {
    slots: Box<[Slot]>,
    /// Next slot the producer writes (only the producer stores it).
    head: AtomicUsize,
    /// Next slot the consumer reads (only the consumer stores it).
    tail: AtomicUsize,
    /// Records refused because the ring was full.
    dropped: AtomicU64,
    /// Records written to the sink and flushed.
    written: AtomicU64,
    /// The sink failed at least once.
    failed: AtomicBool,
}

impl LogRing {
    fn new(capacity: usize) -> Self {
        let slots = (0..capacity.max(2)).map(|_| Slot::default()).collect();
        LogRing {
            slots,
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
            dropped: AtomicU64::new(0),
            written: AtomicU64::new(0),
            failed: AtomicBool::new(false),
        }
    }

    /// Producer side: push or count a drop. Must only be called from one thread at a time.
    fn push(&self, r: &LogRecord) -> bool {
        let h = self.head.load(Ordering::Relaxed);
        let t = self.tail.load(Ordering::Acquire);
        if h.wrapping_sub(t) >= self.slots.len() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        let s = &self.slots[h % self.slots.len()];
        let (head, data) = r.frame.to_words();
        let dir = match r.dir {
            Direction::Tx => 0u64,
            Direction::Rx => 1u64,
        };
        s.ts.store(r.ts_us, Ordering::Relaxed);
        s.head.store(u64::from(head) | dir << 32 | u64::from(r.bus) << 40, Ordering::Relaxed);
        s.data.store(data, Ordering::Relaxed);
        self.head.store(h.wrapping_add(1), Ordering::Release);
        true
    }

    /// Consumer side: pop the oldest record. Must only be called from one thread.
    fn pop(&self) -> Option<LogRecord> {
        let t = self.tail.load(Ordering::Relaxed);
        let h = self.head.load(Ordering::Acquire);
        if t == h {
            return None;
        }
        let s = &self.slots[t % self.slots.len()];
        let ts_us = s.ts.load(Ordering::Relaxed);
        let head = s.head.load(Ordering::Relaxed);
        let data = s.data.load(Ordering::Relaxed);
        self.tail.store(t.wrapping_add(1), Ordering::Release);
        let dir = if head >> 32 & 1 == 1 { Direction::Rx } else { Direction::Tx };
        Some(LogRecord { ts_us, dir, bus: (head >> 40) as u8, frame: CanFrame::from_words(head as u32, data) })
    }
}

/// Wall-clock time [us since the Unix epoch] (clock_gettime through the vDSO; no allocation).
pub fn unix_time_us() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or(0)
}

/// Default log ring capacity \[records\]: 16 cycles of 7 drives' traffic at 20 kHz and more.
pub const LOG_RING_CAPACITY: usize = 8192;

/// A bus that writes every frame sent and received, candump `-L` format, to a file.
/// Over a [`MultiBus`](super::MultiBus) each line names the interface the frame went on
/// (a SYNC sent to every bus is one line per bus, as `candump any` shows it).
///
/// The hot path pushes a `Copy` record into a fixed ring; a writer thread formats and
/// writes. A full ring drops the record and counts it ([`LoggedBus::dropped`]).
pub struct LoggedBus<B: CanBus> {
    inner: B,
    ring: Arc<LogRing>,
    stop: Arc<AtomicBool>,
    writer: Option<JoinHandle<()>>,
    clock: fn() -> u64,
    pushed: u64,
}

impl<B: CanBus> LoggedBus<B> {
    /// Log `inner`'s traffic to `out`, bus b named `ifaces[b]`, wall-clock stamps, default
    /// capacity.
    pub fn new(inner: B, out: impl Write + Send + 'static, ifaces: &[&str]) -> Self {
        Self::with_options(inner, out, ifaces, LOG_RING_CAPACITY, unix_time_us)
    }

    /// Create (truncate) the file at `path` and log to it.
    pub fn create(inner: B, path: &Path, ifaces: &[&str]) -> io::Result<Self> {
        let f = std::fs::File::create(path)?;
        Ok(Self::new(inner, f, ifaces))
    }

    /// Full control: ring `capacity` \[records\] and the `clock` [us since the Unix epoch].
    /// A bus without a name in `ifaces` is logged as `canB`.
    pub fn with_options(
        inner: B,
        out: impl Write + Send + 'static,
        ifaces: &[&str],
        capacity: usize,
        clock: fn() -> u64,
    ) -> Self {
        let ring = Arc::new(LogRing::new(capacity));
        let stop = Arc::new(AtomicBool::new(false));
        let names: Vec<String> = (0..inner.bus_count().max(ifaces.len()))
            .map(|b| ifaces.get(b).map_or_else(|| format!("can{b}"), |s| s.to_string()))
            .collect();
        let (r, s) = (ring.clone(), stop.clone());
        let writer = std::thread::Builder::new()
            .name("can-log".into())
            .spawn(move || writer_loop(&r, &s, &names, out))
            .expect("spawn the CAN log writer thread");
        LoggedBus { inner, ring, stop, writer: Some(writer), clock, pushed: 0 }
    }

    /// Records dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.ring.dropped.load(Ordering::Relaxed)
    }

    /// True once writing to the sink has failed (records after that are discarded).
    pub fn write_failed(&self) -> bool {
        self.ring.failed.load(Ordering::Relaxed)
    }

    /// The wrapped bus.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// The wrapped bus, mutably (frames sent through it directly are not logged).
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }

    /// Block until every record pushed so far is written and flushed (not for the hot path).
    pub fn flush(&self) {
        if let Some(w) = &self.writer {
            w.thread().unpark();
        }
        let target = self.pushed.saturating_sub(self.dropped());
        while self.ring.written.load(Ordering::Acquire) < target && !self.write_failed() {
            if let Some(w) = &self.writer {
                w.thread().unpark();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn log(&mut self, dir: Direction, bus: usize, frame: &CanFrame) {
        self.pushed += 1;
        self.ring.push(&LogRecord { ts_us: (self.clock)(), dir, bus: bus as u8, frame: *frame });
    }
}

impl<B: CanBus> CanBus for LoggedBus<B> {
    /// Sends, then logs one line per bus the frame went on: a frame for several buses (a
    /// SYNC) is sent on each in turn, logged where it was sent, and the first error returned.
    fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        let mask = self.inner.route(f);
        if mask.count_ones() <= 1 {
            self.inner.send(f)?;
            self.log(Direction::Tx, if mask == 0 { 0 } else { mask.trailing_zeros() as usize }, f);
            return Ok(());
        }
        let mut first = Ok(());
        for b in buses_of(mask) {
            match self.inner.send_on(b, f) {
                Ok(()) => self.log(Direction::Tx, b, f),
                Err(e) => first = first.and(Err(e)),
            }
        }
        first
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        Ok(self.try_recv_on()?.map(|(_, f)| f))
    }

    fn bus_count(&self) -> usize {
        self.inner.bus_count()
    }

    fn route(&self, f: &CanFrame) -> u32 {
        self.inner.route(f)
    }

    fn send_on(&mut self, bus: usize, f: &CanFrame) -> Result<(), BusError> {
        self.inner.send_on(bus, f)?;
        self.log(Direction::Tx, bus, f);
        Ok(())
    }

    fn try_recv_on(&mut self) -> Result<Option<(usize, CanFrame)>, BusError> {
        let r = self.inner.try_recv_on()?;
        if let Some((b, f)) = &r {
            self.log(Direction::Rx, *b, f);
        }
        Ok(r)
    }
}

impl<B: CanBus> Drop for LoggedBus<B> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(w) = self.writer.take() {
            w.thread().unpark();
            let _ = w.join();
        }
    }
}

/// The writer thread: drain, write, flush; park up to 5 ms when idle; drain once more on stop.
fn writer_loop(ring: &LogRing, stop: &AtomicBool, ifaces: &[String], out: impl Write) {
    let mut w = io::BufWriter::with_capacity(64 * 1024, out);
    loop {
        let stopping = stop.load(Ordering::Acquire);
        let mut n = 0u64;
        while let Some(r) = ring.pop() {
            if !ring.failed.load(Ordering::Relaxed) {
                let iface = ifaces.get(usize::from(r.bus)).map_or("can?", String::as_str);
                let line = CandumpLine { ts_us: r.ts_us, iface, frame: r.frame };
                if writeln!(w, "{line}").is_err() {
                    ring.failed.store(true, Ordering::Relaxed);
                }
            }
            n += 1;
        }
        if n > 0 {
            if w.flush().is_err() {
                ring.failed.store(true, Ordering::Relaxed);
            }
            ring.written.fetch_add(n, Ordering::Release);
        }
        if stopping {
            return;
        }
        if n == 0 {
            std::thread::park_timeout(Duration::from_millis(5));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bus_error_bits_round_trip() {
        for e in [
            BusError::TxQueueFull,
            BusError::BusOff,
            BusError::ErrorFrame(0x40),
            BusError::Io(-5),
            BusError::Io(libc::ENETDOWN),
            BusError::Closed,
            BusError::NoCanSupport,
            BusError::NoSuchInterface,
        ] {
            assert_ne!(e.to_bits(), 0);
            assert_eq!(BusError::from_bits(e.to_bits()), Some(e));
        }
        assert_eq!(BusError::from_bits(0), None);
    }

    #[test]
    fn error_frames_are_named_by_kind() {
        assert_eq!(BusError::ErrorFrame(0x40).kind(), "bus_off");
        assert_eq!(BusError::ErrorFrame(0x04 | 0x20 << 16).kind(), "error_passive");
        assert_eq!(BusError::ErrorFrame(0x04 | 0x10 << 16).kind(), "error_passive");
        assert_eq!(BusError::ErrorFrame(0x20).kind(), "no_ack");
        assert_eq!(BusError::ErrorFrame(0x08).kind(), "protocol");
        assert_eq!(BusError::ErrorFrame(0x04 | 0x04 << 16).kind(), "controller");
        assert_eq!(BusError::TxQueueFull.kind(), "tx_queue_full");
    }

    #[test]
    fn ring_is_fifo_and_counts_drops_when_full() {
        let ring = LogRing::new(4);
        let rec = |i: u64| LogRecord {
            ts_us: i,
            dir: Direction::Rx,
            bus: i as u8 % 3,
            frame: CanFrame::fixed(i as u16, [i as u8]),
        };
        for i in 0..6 {
            ring.push(&rec(i));
        }
        assert_eq!(ring.dropped.load(Ordering::Relaxed), 2);
        for i in 0..4 {
            assert_eq!(ring.pop(), Some(rec(i)));
        }
        assert_eq!(ring.pop(), None);
        ring.push(&rec(9));
        assert_eq!(ring.pop(), Some(rec(9)));
    }
}
