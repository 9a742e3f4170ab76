//! Lock-free single-slot cells that carry `Copy` values between the real-time thread and
//! everything else: a seqlock ([`SeqLock`]) for commands, telemetry and the simulated
//! catheter's measurement, its reading end ([`SlotReader`]), and an owned-pointer slot ([`BoxSlot`]) that hands a prepared
//! configuration to the real-time thread and takes the old one back.
//!
//! Real-time rules: [`SeqLock::try_read`] and [`SeqLock::write`] never allocate or
//! block (a writer waits only for another writer's memcpy, and the real-time thread is the
//! only writer of what it writes). [`BoxSlot::take`] and [`BoxSlot::put_if_empty`] are one
//! atomic swap each and never free memory, so the real-time thread never calls the allocator.

use std::cell::UnsafeCell;
use std::mem::MaybeUninit;
use std::ptr;
use std::sync::Arc;
use std::sync::atomic::{AtomicPtr, AtomicU64, Ordering, fence};

/// A single-slot seqlock of a `Copy` value: the latest write wins, readers never block writers.
///
/// The sequence number is odd while a write is in progress; a reader copies the value as
/// raw bytes (`MaybeUninit`) and keeps it only when the sequence number was even and
/// unchanged around the copy, so a torn copy is never interpreted (the crossbeam
/// `AtomicCell` fallback uses the same scheme).
pub struct SeqLock<T: Copy> {
    seq: AtomicU64,
    data: UnsafeCell<T>,
}

// SAFETY: every access to `data` is bracketed by the sequence protocol above; a value is
// only handed out when no write overlapped its copy, and `T: Copy` has no drop glue.
unsafe impl<T: Copy + Send> Sync for SeqLock<T> {}
// SAFETY: as above; the cell owns a plain `Copy` value.
unsafe impl<T: Copy + Send> Send for SeqLock<T> {}

impl<T: Copy> SeqLock<T> {
    /// A slot holding `v` (version 0).
    pub fn new(v: T) -> Self {
        SeqLock { seq: AtomicU64::new(0), data: UnsafeCell::new(v) }
    }

    /// Publish `v`; concurrent writers take turns (each waits only for a memcpy).
    pub fn write(&self, v: &T) {
        let mut s = self.seq.load(Ordering::Relaxed);
        loop {
            if s & 1 == 0 {
                match self.seq.compare_exchange_weak(s, s + 1, Ordering::Acquire, Ordering::Relaxed) {
                    Ok(_) => break,
                    Err(x) => s = x,
                }
            } else {
                std::hint::spin_loop();
                s = self.seq.load(Ordering::Relaxed);
            }
        }
        fence(Ordering::Release);
        // SAFETY: we hold the odd sequence number, so no other writer touches `data`;
        // readers that overlap this write discard their copy.
        unsafe { ptr::write_volatile(self.data.get(), *v) };
        self.seq.store(s + 2, Ordering::Release);
    }

    /// The latest value, or `None` if a write overlapped the copy (try again later).
    pub fn try_read(&self) -> Option<T> {
        let s1 = self.seq.load(Ordering::Acquire);
        if s1 & 1 == 1 {
            return None;
        }
        // SAFETY: a raw byte copy into MaybeUninit; it is only assumed initialised below
        // when no write overlapped it.
        let v = unsafe { ptr::read_volatile(self.data.get() as *const MaybeUninit<T>) };
        fence(Ordering::Acquire);
        if self.seq.load(Ordering::Relaxed) == s1 {
            // SAFETY: the sequence number was even and unchanged: the copy is a whole value.
            Some(unsafe { v.assume_init() })
        } else {
            None
        }
    }

    /// The latest value, retrying while writes overlap (not for the real-time thread).
    pub fn read(&self) -> T {
        loop {
            if let Some(v) = self.try_read() {
                return v;
            }
            std::hint::spin_loop();
        }
    }

    /// How many writes have completed (changes exactly when a new value is published).
    pub fn version(&self) -> u64 {
        self.seq.load(Ordering::Acquire) / 2
    }
}

/// A slot owning at most one boxed value, handed between threads by atomic pointer swaps.
pub struct BoxSlot<T> {
    ptr: AtomicPtr<T>,
}

impl<T> Default for BoxSlot<T> {
    fn default() -> Self {
        BoxSlot { ptr: AtomicPtr::new(ptr::null_mut()) }
    }
}

impl<T> BoxSlot<T> {
    /// Put `v` in, returning what was there (the caller drops it, off the real-time thread).
    pub fn replace(&self, v: Box<T>) -> Option<Box<T>> {
        let old = self.ptr.swap(Box::into_raw(v), Ordering::AcqRel);
        // SAFETY: every non-null pointer in the slot came from Box::into_raw and is owned by the slot.
        (!old.is_null()).then(|| unsafe { Box::from_raw(old) })
    }

    /// Put `v` in only if the slot is empty; otherwise give it back.
    pub fn put_if_empty(&self, v: Box<T>) -> Result<(), Box<T>> {
        let raw = Box::into_raw(v);
        match self.ptr.compare_exchange(ptr::null_mut(), raw, Ordering::AcqRel, Ordering::Acquire) {
            Ok(_) => Ok(()),
            // SAFETY: `raw` was not stored; we still own it.
            Err(_) => Err(unsafe { Box::from_raw(raw) }),
        }
    }

    /// Take the value out, if any.
    pub fn take(&self) -> Option<Box<T>> {
        let old = self.ptr.swap(ptr::null_mut(), Ordering::AcqRel);
        // SAFETY: as in `replace`.
        (!old.is_null()).then(|| unsafe { Box::from_raw(old) })
    }

    /// True when the slot holds nothing.
    pub fn is_empty(&self) -> bool {
        self.ptr.load(Ordering::Acquire).is_null()
    }
}

impl<T> Drop for BoxSlot<T> {
    fn drop(&mut self) {
        drop(self.take());
    }
}

/// The reading end of a shared [`SeqLock`]: cheap to clone, hands out copies of the latest value.
pub struct SlotReader<T: Copy> {
    slot: Arc<SeqLock<T>>,
}

impl<T: Copy> Clone for SlotReader<T> {
    fn clone(&self) -> Self {
        SlotReader { slot: self.slot.clone() }
    }
}

impl<T: Copy> SlotReader<T> {
    /// A reader of `slot`.
    pub fn new(slot: Arc<SeqLock<T>>) -> Self {
        SlotReader { slot }
    }

    /// The latest value (retries while a write overlaps; not for the real-time thread).
    pub fn read(&self) -> T {
        self.slot.read()
    }

    /// The latest value, or `None` if a write overlapped (real-time safe: never waits).
    pub fn try_read(&self) -> Option<T> {
        self.slot.try_read()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn readers_never_see_a_torn_value() {
        let s = Arc::new(SeqLock::new([0u64; 32]));
        let w = {
            let s = s.clone();
            std::thread::spawn(move || {
                for i in 1..=20_000u64 {
                    s.write(&[i; 32]);
                }
            })
        };
        let mut last = 0;
        while last < 20_000 {
            if let Some(v) = s.try_read() {
                assert!(v.iter().all(|&x| x == v[0]), "torn read {v:?}");
                assert!(v[0] >= last);
                last = v[0];
            }
        }
        w.join().unwrap();
        assert_eq!(s.version(), 20_000);
    }

    #[test]
    fn box_slot_hands_over_once() {
        let s = BoxSlot::default();
        assert!(s.put_if_empty(Box::new(1)).is_ok());
        assert_eq!(s.put_if_empty(Box::new(2)), Err(Box::new(2)));
        assert_eq!(s.take(), Some(Box::new(1)));
        assert!(s.is_empty());
        assert_eq!(s.replace(Box::new(3)), None);
    }
}

/// A fixed-capacity single-producer single-consumer ring of `Copy` values, split into its
/// two ends by [`ring`]: a [`RingProducer`] (the real-time thread) that never blocks, never
/// allocates and counts what does not fit, and a [`RingConsumer`] (a writer thread).
///
/// The producer writes a slot, then publishes it by storing `head` (Release); the consumer
/// reads slots below `head` (Acquire) and frees them by storing `tail` (Release), which the
/// producer reads (Acquire) before reusing a slot. Each end is one value, not `Clone`, so
/// there is exactly one of each.
struct RingShared<T: Copy> {
    slots: Box<[UnsafeCell<MaybeUninit<T>>]>,
    head: std::sync::atomic::AtomicUsize,
    tail: std::sync::atomic::AtomicUsize,
    dropped: AtomicU64,
}

// SAFETY: a slot is written only by the one producer while it is free (index in
// [tail + cap, ...) excluded by the head/tail check) and read only by the one consumer after
// its publication; `T: Copy` has no drop glue, so abandoned slots need no cleanup.
unsafe impl<T: Copy + Send> Sync for RingShared<T> {}
// SAFETY: as above.
unsafe impl<T: Copy + Send> Send for RingShared<T> {}

/// The writing end of a [`ring`].
pub struct RingProducer<T: Copy> {
    shared: Arc<RingShared<T>>,
}

/// The reading end of a [`ring`].
pub struct RingConsumer<T: Copy> {
    shared: Arc<RingShared<T>>,
}

/// A ring of `capacity` slots (at least 2), allocated here once.
pub fn ring<T: Copy>(capacity: usize) -> (RingProducer<T>, RingConsumer<T>) {
    let slots = (0..capacity.max(2)).map(|_| UnsafeCell::new(MaybeUninit::uninit())).collect();
    let shared = Arc::new(RingShared {
        slots,
        head: std::sync::atomic::AtomicUsize::new(0),
        tail: std::sync::atomic::AtomicUsize::new(0),
        dropped: AtomicU64::new(0),
    });
    (RingProducer { shared: shared.clone() }, RingConsumer { shared })
}

impl<T: Copy> RingProducer<T> {
    /// Append `v`, or count it dropped when the ring is full; false when dropped.
    pub fn push(&mut self, v: &T) -> bool {
        let s = &*self.shared;
        let h = s.head.load(Ordering::Relaxed);
        let t = s.tail.load(Ordering::Acquire);
        if h.wrapping_sub(t) >= s.slots.len() {
            s.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        // SAFETY: slot h is free (h - t < capacity) and only this producer writes slots.
        unsafe { (*s.slots[h % s.slots.len()].get()).write(*v) };
        s.head.store(h.wrapping_add(1), Ordering::Release);
        true
    }

    /// Values dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Free slots now (at least this many pushes will succeed).
    pub fn room(&self) -> usize {
        let s = &*self.shared;
        s.slots.len() - s.head.load(Ordering::Relaxed).wrapping_sub(s.tail.load(Ordering::Acquire))
    }
}

impl<T: Copy> RingConsumer<T> {
    /// The oldest value, if any.
    pub fn pop(&mut self) -> Option<T> {
        let s = &*self.shared;
        let t = s.tail.load(Ordering::Relaxed);
        let h = s.head.load(Ordering::Acquire);
        if t == h {
            return None;
        }
        // SAFETY: slot t was written and published by the producer (t < head, Acquire
        // above) and is not reused before the tail store below.
        let v = unsafe { (*s.slots[t % s.slots.len()].get()).assume_init() };
        s.tail.store(t.wrapping_add(1), Ordering::Release);
        Some(v)
    }

    /// Values waiting.
    pub fn len(&self) -> usize {
        let s = &*self.shared;
        s.head.load(Ordering::Acquire).wrapping_sub(s.tail.load(Ordering::Acquire))
    }

    /// True when nothing waits.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Values the producer dropped because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod ring_tests {
    use super::*;

    #[test]
    fn ring_is_fifo_counts_drops_and_crosses_threads() {
        let (mut p, mut c) = ring::<u64>(4);
        for i in 0..6 {
            p.push(&i);
        }
        assert_eq!((p.dropped(), c.len()), (2, 4));
        assert_eq!(std::iter::from_fn(|| c.pop()).collect::<Vec<_>>(), [0, 1, 2, 3]);
        // A million values through a small ring between two threads arrive in order, or
        // are counted dropped: never torn, never twice.
        let (mut p, mut c) = ring::<[u64; 4]>(64);
        let t = std::thread::spawn(move || {
            for i in 0..1_000_000u64 {
                p.push(&[i, i * 3, i * 5, !i]);
            }
            p
        });
        let mut last = None::<u64>;
        let mut got = 0u64;
        loop {
            match c.pop() {
                Some(v) => {
                    assert_eq!(v, [v[0], v[0] * 3, v[0] * 5, !v[0]], "torn");
                    assert!(last.is_none_or(|l| v[0] > l), "out of order");
                    last = Some(v[0]);
                    got += 1;
                }
                None if t.is_finished() && c.is_empty() => break,
                None => std::hint::spin_loop(),
            }
        }
        let p = t.join().unwrap();
        assert_eq!(got + p.dropped(), 1_000_000);
    }
}
