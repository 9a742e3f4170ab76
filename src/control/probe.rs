//! An optional measurement probe for load benches (`benches/server_load.rs`): the real-time
//! thread records, when a probe is attached ([`super::Controller::attach_probe`]):
//!
//! - for each cycle that applied a fresh operator command (resolved it and moved the
//!   targets toward it), the command's `seq`, the cycle number and the `CLOCK_MONOTONIC`
//!   time \[ns\] just after that cycle's first RPDO1 was handed to the bus;
//! - every cycle's wake-up jitter in a histogram of 1 us buckets (to 2 ms, then one
//!   overflow bucket), and its overruns, so a load benchmark can take the figures of a time window
//!   (the controller's own [`super::LoopStats`] are cumulative since start).
//!
//! Everything is allocated when the probe is built; recording is a few relaxed atomic
//! stores and one `clock_gettime`, no allocation, no lock. With no probe attached the
//! loop pays one atomic load per cycle. One writer (the real-time thread), any readers.

use std::sync::atomic::{AtomicU64, Ordering};

/// Jitter buckets of 1 us below this bound \[us\]; one overflow bucket above.
pub const JITTER_FINE_US: usize = 2000;

/// One applied command as the probe recorded it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Applied {
    /// The operator's command sequence number.
    pub seq: u64,
    /// The control cycle that applied it (telemetry `seq`).
    pub cycle: u64,
    /// `CLOCK_MONOTONIC` \[ns\] just after the cycle's first RPDO1 was sent.
    pub bus_ns: u64,
}

#[derive(Default)]
struct Slot {
    seq: AtomicU64,
    cycle: AtomicU64,
    bus_ns: AtomicU64,
}

/// See the module documentation.
pub struct Probe {
    ring: Box<[Slot]>,
    /// Records written so far (the next index, modulo the ring).
    written: AtomicU64,
    jitter: Box<[AtomicU64]>,
    cycles: AtomicU64,
    overruns: AtomicU64,
}

/// A copy of the probe's cycle counters and jitter histogram at one moment.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CycleSnapshot {
    /// Cycles recorded.
    pub cycles: u64,
    /// Of which overran.
    pub overruns: u64,
    /// Jitter histogram: bucket i counts [i, i + 1) us; the last bucket is >= 2 ms.
    pub jitter: Vec<u64>,
}

impl CycleSnapshot {
    /// What happened between `earlier` and `self`.
    pub fn since(&self, earlier: &CycleSnapshot) -> CycleSnapshot {
        CycleSnapshot {
            cycles: self.cycles - earlier.cycles,
            overruns: self.overruns - earlier.overruns,
            jitter: self.jitter.iter().zip(&earlier.jitter).map(|(a, b)| a - b).collect(),
        }
    }

    /// The `p` quantile (0..1) of the jitter \[us\] (bucket lower bound; 2000 = overflow).
    pub fn jitter_quantile_us(&self, p: f64) -> f64 {
        let total: u64 = self.jitter.iter().sum();
        if total == 0 {
            return 0.0;
        }
        let want = ((p * total as f64).ceil() as u64).max(1);
        let mut cum = 0;
        for (i, &c) in self.jitter.iter().enumerate() {
            cum += c;
            if cum >= want {
                return i as f64;
            }
        }
        JITTER_FINE_US as f64
    }
}

impl Probe {
    /// A probe keeping the last `capacity` applied commands (readers must drain faster).
    pub fn new(capacity: usize) -> Probe {
        Probe {
            ring: (0..capacity.max(1)).map(|_| Slot::default()).collect(),
            written: AtomicU64::new(0),
            jitter: (0..=JITTER_FINE_US).map(|_| AtomicU64::new(0)).collect(),
            cycles: AtomicU64::new(0),
            overruns: AtomicU64::new(0),
        }
    }

    /// Real-time thread: a cycle applied command `seq` and sent its first RPDO1 at `bus_ns`.
    pub(crate) fn applied(&self, seq: u64, cycle: u64, bus_ns: u64) {
        let w = self.written.load(Ordering::Relaxed);
        let s = &self.ring[(w % self.ring.len() as u64) as usize];
        s.seq.store(seq, Ordering::Relaxed);
        s.cycle.store(cycle, Ordering::Relaxed);
        s.bus_ns.store(bus_ns, Ordering::Relaxed);
        self.written.store(w + 1, Ordering::Release);
    }

    /// Real-time thread: one cycle's wake-up jitter [ns] and whether it overran.
    pub(crate) fn cycle(&self, jitter_ns: u64, overrun: bool) {
        let b = ((jitter_ns / 1000) as usize).min(JITTER_FINE_US);
        self.jitter[b].fetch_add(1, Ordering::Relaxed);
        self.cycles.fetch_add(1, Ordering::Relaxed);
        if overrun {
            self.overruns.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Records written so far.
    pub fn written(&self) -> u64 {
        self.written.load(Ordering::Acquire)
    }

    /// Append the records from index `from` up to now to `out`; returns the next index.
    /// Records older than the ring's capacity are gone (skipped).
    pub fn drain_into(&self, from: u64, out: &mut Vec<Applied>) -> u64 {
        let to = self.written();
        let cap = self.ring.len() as u64;
        for i in from.max(to.saturating_sub(cap))..to {
            let s = &self.ring[(i % cap) as usize];
            out.push(Applied {
                seq: s.seq.load(Ordering::Relaxed),
                cycle: s.cycle.load(Ordering::Relaxed),
                bus_ns: s.bus_ns.load(Ordering::Relaxed),
            });
        }
        to
    }

    /// The cycle counters and jitter histogram now.
    pub fn snapshot(&self) -> CycleSnapshot {
        CycleSnapshot {
            cycles: self.cycles.load(Ordering::Relaxed),
            overruns: self.overruns.load(Ordering::Relaxed),
            jitter: self.jitter.iter().map(|a| a.load(Ordering::Relaxed)).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::VirtualBus;
    use crate::config::Config;
    use crate::control::{Command, ControlCore, State};
    use crate::sim::SimRig;
    use std::sync::Arc;

    #[test]
    fn ring_and_histogram() {
        let p = Probe::new(4);
        for i in 1..=6 {
            p.applied(i, 10 * i, 100 * i);
        }
        let mut v = Vec::new();
        assert_eq!(p.drain_into(0, &mut v), 6);
        assert_eq!(v.iter().map(|a| a.seq).collect::<Vec<_>>(), [3, 4, 5, 6]);
        assert_eq!(v[0], Applied { seq: 3, cycle: 30, bus_ns: 300 });
        let a = p.snapshot();
        p.cycle(1500, false);
        p.cycle(9_000_000, true);
        let d = p.snapshot().since(&a);
        assert_eq!((d.cycles, d.overruns), (2, 1));
        assert_eq!(d.jitter_quantile_us(0.5), 1.0);
        assert_eq!(d.jitter_quantile_us(0.99), 2000.0);
    }

    /// A command posted to a probed core is recorded once, in the cycle that applies it.
    #[test]
    fn records_the_cycle_that_applies_a_command() {
        let cfg = Config::default_config();
        let bus = VirtualBus::new();
        let node = bus.node();
        let mut rig = SimRig::new(&cfg, bus.node());
        rig.step(0.0, 0.0);
        let (mut core, link) = ControlCore::new(&cfg, Box::new(node), None).unwrap();
        let probe = Arc::new(Probe::new(64));
        assert!(link.probe.set(probe.clone()).is_ok());
        let mut k = 0u64;
        while core.telemetry().state != State::Holding {
            k += 1;
            assert!(k < 5000, "never enabled");
            core.cycle(k * 1_000_000);
            rig.step(k as f64 * 1e-3 + 0.4e-3, 1e-3);
        }
        assert_eq!(probe.written(), 0);
        link.command(Command::new([20.0, 0.0], None, 7));
        for _ in 0..5 {
            k += 1;
            core.cycle(k * 1_000_000);
            rig.step(k as f64 * 1e-3 + 0.4e-3, 1e-3);
        }
        let mut v = Vec::new();
        probe.drain_into(0, &mut v);
        assert_eq!(v.len(), 1, "{v:?}");
        assert_eq!(v[0].seq, 7);
        assert_eq!(v[0].cycle, k - 4);
        assert!(v[0].bus_ns > 0);
    }
}
