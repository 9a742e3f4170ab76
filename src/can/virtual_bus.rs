//! The in-process virtual CAN bus: one shared medium, many node handles.
//!
//! Like a real bus, every frame a node sends reaches every other node, all in one global
//! order (the order in which senders won the medium), and never comes back to its sender.
//! The medium is a fixed ring of slots; senders claim a slot with one compare-and-swap and
//! publish it with a sequence number (a seqlock made only of atomics, no `unsafe`), and
//! each node reads with its own cursor. No mutex, no allocation per frame, and a sender
//! never waits for a receiver: a receiver that falls a whole ring behind loses the oldest
//! frames and counts them as overruns, as a CAN controller drops frames on RX overflow.
//!
//! [`NodeControl`] injects faults: make a node's `send` or `try_recv` fail with a chosen
//! [`BusError`], once or until cleared.

use super::bus::{BusError, CanBus};
use super::frame::CanFrame;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering, fence};

/// Default medium capacity \[frames\]: about a second of 3 drives' traffic at 1 kHz.
pub const DEFAULT_CAPACITY: usize = 4096;

/// Bit 63 of a fault cell: fail only the next call.
const ONCE: u64 = 1 << 63;

/// One slot of the medium. `seq` is 0 (never used), 2t + 1 (ticket t being written) or
/// 2t + 2 (ticket t published); `head` holds the frame header and the sender's index.
#[derive(Default)]
struct Slot {
    seq: AtomicU64,
    head: AtomicU64,
    data: AtomicU64,
}

struct Medium {
    slots: Box<[Slot]>,
    /// Next ticket (global sequence number) to claim.
    tail: AtomicU64,
    /// Index the next node handle gets.
    next_node: AtomicU32,
}

/// The virtual bus: hands out node handles that all share one medium.
#[derive(Clone)]
pub struct VirtualBus {
    medium: Arc<Medium>,
}

impl Default for VirtualBus {
    fn default() -> Self {
        Self::new()
    }
}

impl VirtualBus {
    /// A bus with [`DEFAULT_CAPACITY`] frames of medium.
    pub fn new() -> Self {
        Self::with_capacity(DEFAULT_CAPACITY)
    }

    /// A bus whose medium holds `capacity` frames (at least 2): how far a reader may lag.
    pub fn with_capacity(capacity: usize) -> Self {
        let slots = (0..capacity.max(2)).map(|_| Slot::default()).collect();
        VirtualBus { medium: Arc::new(Medium { slots, tail: AtomicU64::new(0), next_node: AtomicU32::new(0) }) }
    }

    /// A new node on the bus; it receives every frame other nodes send from now on.
    pub fn node(&self) -> VirtualNode {
        let index = self.medium.next_node.fetch_add(1, Ordering::Relaxed);
        VirtualNode {
            medium: self.medium.clone(),
            index,
            cursor: self.medium.tail.load(Ordering::Acquire),
            control: NodeControl { shared: Arc::new(NodeShared::default()) },
        }
    }

    /// Frames sent on the bus so far (claimed tickets).
    pub fn frames_sent(&self) -> u64 {
        self.medium.tail.load(Ordering::Relaxed)
    }
}

#[derive(Default)]
struct NodeShared {
    overruns: AtomicU64,
    send_fault: AtomicU64,
    recv_fault: AtomicU64,
}

/// A handle to inject faults into one node and read its counters, from any thread.
#[derive(Clone)]
pub struct NodeControl {
    shared: Arc<NodeShared>,
}

impl NodeControl {
    /// Make every `send` of the node fail with `err` until called with `None`.
    pub fn fail_send(&self, err: Option<BusError>) {
        self.shared.send_fault.store(err.map_or(0, BusError::to_bits), Ordering::Release);
    }

    /// Make only the node's next `send` fail with `err`.
    pub fn fail_next_send(&self, err: BusError) {
        self.shared.send_fault.store(err.to_bits() | ONCE, Ordering::Release);
    }

    /// Make every `try_recv` of the node fail with `err` until called with `None`.
    pub fn fail_recv(&self, err: Option<BusError>) {
        self.shared.recv_fault.store(err.map_or(0, BusError::to_bits), Ordering::Release);
    }

    /// Make only the node's next `try_recv` fail with `err`.
    pub fn fail_next_recv(&self, err: BusError) {
        self.shared.recv_fault.store(err.to_bits() | ONCE, Ordering::Release);
    }

    /// Frames this node lost because it fell a whole medium behind.
    pub fn overruns(&self) -> u64 {
        self.shared.overruns.load(Ordering::Relaxed)
    }
}

/// An injected fault, if any; a one-shot fault is consumed.
fn take_fault(cell: &AtomicU64) -> Option<BusError> {
    let v = cell.load(Ordering::Acquire);
    if v == 0 {
        return None;
    }
    if v & ONCE != 0 && cell.compare_exchange(v, 0, Ordering::AcqRel, Ordering::Relaxed).is_err() {
        return take_fault(cell);
    }
    BusError::from_bits(v & !ONCE)
}

/// One node on a [`VirtualBus`]; implements [`CanBus`]. Move it to the thread that uses it.
pub struct VirtualNode {
    medium: Arc<Medium>,
    index: u32,
    cursor: u64,
    control: NodeControl,
}

impl VirtualNode {
    /// The node's fault-injection and counter handle.
    pub fn control(&self) -> NodeControl {
        self.control.clone()
    }

    /// Frames this node lost because it fell a whole medium behind.
    pub fn overruns(&self) -> u64 {
        self.control.overruns()
    }

    /// This node's index on the bus (0 for the first handle).
    pub fn index(&self) -> u32 {
        self.index
    }
}

impl CanBus for VirtualNode {
    fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        if let Some(e) = take_fault(&self.control.shared.send_fault) {
            return Err(e);
        }
        let m = &*self.medium;
        let n = m.slots.len() as u64;
        let (head, data) = f.to_words();
        let head = u64::from(head) | u64::from(self.index) << 32;
        loop {
            let t = m.tail.load(Ordering::Acquire);
            let slot = &m.slots[(t % n) as usize];
            // The slot is free for ticket t once ticket t - n has been published in it.
            let free = if t >= n { 2 * (t - n) + 2 } else { 0 };
            if slot.seq.load(Ordering::Acquire) != free {
                if m.tail.load(Ordering::Acquire) != t {
                    continue; // another sender won ticket t meanwhile
                }
                // A sender of ticket t - n stalled mid-write for a whole ring of traffic.
                return Err(BusError::TxQueueFull);
            }
            if m.tail.compare_exchange_weak(t, t + 1, Ordering::AcqRel, Ordering::Relaxed).is_ok() {
                slot.seq.store(2 * t + 1, Ordering::Relaxed);
                fence(Ordering::Release);
                slot.head.store(head, Ordering::Relaxed);
                slot.data.store(data, Ordering::Relaxed);
                slot.seq.store(2 * t + 2, Ordering::Release);
                return Ok(());
            }
        }
    }

    fn try_recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        if let Some(e) = take_fault(&self.control.shared.recv_fault) {
            return Err(e);
        }
        let m = &*self.medium;
        let n = m.slots.len() as u64;
        loop {
            let r = self.cursor;
            let slot = &m.slots[(r % n) as usize];
            let want = 2 * r + 2;
            let s1 = slot.seq.load(Ordering::Acquire);
            if s1 < want {
                return Ok(None); // ticket r not claimed yet, or still being written
            }
            if s1 == want {
                let head = slot.head.load(Ordering::Relaxed);
                let data = slot.data.load(Ordering::Relaxed);
                fence(Ordering::Acquire);
                if slot.seq.load(Ordering::Relaxed) == want {
                    self.cursor = r + 1;
                    if (head >> 32) as u32 == self.index {
                        continue; // our own frame: no loopback to the sender
                    }
                    return Ok(Some(CanFrame::from_words(head as u32, data)));
                }
            }
            // Lapped: the slot already holds a later ticket. Skip to the oldest frame kept.
            let oldest = m.tail.load(Ordering::Acquire).saturating_sub(n);
            let next = oldest.max(r + 1);
            self.control.shared.overruns.fetch_add(next - r, Ordering::Relaxed);
            self.cursor = next;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_reaches_every_other_node_but_not_its_sender() {
        let bus = VirtualBus::new();
        let (mut a, mut b, mut c) = (bus.node(), bus.node(), bus.node());
        let f = CanFrame::fixed(0x123, [1, 2, 3]);
        a.send(&f).unwrap();
        assert_eq!(a.try_recv(), Ok(None));
        assert_eq!(b.try_recv(), Ok(Some(f)));
        assert_eq!(c.try_recv(), Ok(Some(f)));
        assert_eq!(b.try_recv(), Ok(None));
        assert_eq!(bus.frames_sent(), 1);
    }

    #[test]
    fn a_lapped_reader_counts_overruns_and_resumes_with_the_oldest_kept() {
        let bus = VirtualBus::with_capacity(4);
        let (mut a, mut b) = (bus.node(), bus.node());
        for i in 0..10u8 {
            a.send(&CanFrame::fixed(0x100, [i])).unwrap();
        }
        // Tickets 0..5 were overwritten; 6..9 are still in the medium.
        assert_eq!(b.try_recv().unwrap().map(|f| f.data[0]), Some(6));
        assert_eq!(b.overruns(), 6);
        for i in 7..10u8 {
            assert_eq!(b.try_recv().unwrap().map(|f| f.data[0]), Some(i));
        }
        assert_eq!(b.try_recv(), Ok(None));
    }
}
