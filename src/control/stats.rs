//! Loop timing statistics: fixed-bucket histograms (no allocation after construction) of
//! wake-up jitter and compute time, overrun counts, and the `Copy` [`LoopStats`] summary
//! that telemetry and `/metrics` report.

/// Buckets of 1 us below this bound [us].
const FINE_US: u64 = 2000;
/// Width of the coarse buckets above `FINE_US` [us].
const COARSE_US: u64 = 100;
/// Number of coarse buckets (up to 100 ms); beyond that one overflow bucket.
const COARSE: usize = 980;
/// Total buckets.
pub const BUCKETS: usize = FINE_US as usize + COARSE + 1;

/// A histogram of durations \[ns\] in fixed buckets: 1 us wide to 2 ms, 100 us wide to 100 ms.
#[derive(Clone)]
pub struct Histogram {
    counts: Box<[u64; BUCKETS]>,
    total: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram { counts: Box::new([0; BUCKETS]), total: 0, max_ns: 0 }
    }
}

/// Percentiles of a histogram \[us\] (bucket lower bounds; `max` exact).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Percentiles {
    /// Median \[us\].
    pub p50: f64,
    /// 99th percentile \[us\].
    pub p99: f64,
    /// 99.9th percentile \[us\].
    pub p999: f64,
    /// Largest sample \[us\].
    pub max: f64,
}

fn bucket_of(ns: u64) -> usize {
    let us = ns / 1000;
    if us < FINE_US { us as usize } else { (FINE_US as usize + ((us - FINE_US) / COARSE_US) as usize).min(BUCKETS - 1) }
}

fn lower_us(b: usize) -> f64 {
    if (b as u64) < FINE_US { b as f64 } else { (FINE_US + (b as u64 - FINE_US) * COARSE_US) as f64 }
}

impl Histogram {
    /// Count one sample \[ns\].
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket_of(ns)] += 1;
        self.total += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Samples counted.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Forget every sample.
    pub fn clear(&mut self) {
        self.counts.fill(0);
        self.total = 0;
        self.max_ns = 0;
    }

    /// p50, p99, p99.9 and max \[us\]; zeros when empty.
    pub fn percentiles(&self) -> Percentiles {
        if self.total == 0 {
            return Percentiles::default();
        }
        let want = |p: f64| ((p * self.total as f64).ceil() as u64).max(1);
        let targets = [want(0.5), want(0.99), want(0.999)];
        let mut out = [0.0; 3];
        let mut k = 0;
        let mut cum = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            cum += c;
            while k < 3 && cum >= targets[k] {
                out[k] = lower_us(b);
                k += 1;
            }
            if k == 3 {
                break;
            }
        }
        Percentiles { p50: out[0], p99: out[1], p999: out[2], max: self.max_ns as f64 / 1000.0 }
    }
}

/// How the loop waits for its deadlines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum WaitMode {
    /// `clock_nanosleep` to the deadline.
    #[default]
    Sleep,
    /// `clock_nanosleep` to `spin_margin_us` before the deadline, then spin on the clock.
    Spin,
}

impl WaitMode {
    /// `"sleep"` or `"spin"`.
    pub fn name(self) -> &'static str {
        match self {
            WaitMode::Sleep => "sleep",
            WaitMode::Spin => "spin",
        }
    }
}

/// The loop's timing summary, `Copy` so it travels in telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LoopStats {
    /// Configured control rate \[Hz\].
    pub rate_hz: u32,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles whose work ended past the next deadline.
    pub overruns: u64,
    /// Deadlines skipped after overruns.
    pub skipped: u64,
    /// Wake-up jitter, actual wake minus deadline \[us\].
    pub jitter: Percentiles,
    /// Compute time of a cycle, wake to end of work \[us\].
    pub compute: Percentiles,
    /// CAN frames sent.
    pub frames_sent: u64,
    /// CAN frames received.
    pub frames_received: u64,
    /// How the loop waited.
    pub mode: WaitMode,
    /// SCHED_FIFO was granted.
    pub sched_fifo: bool,
    /// mlockall succeeded.
    pub mlockall: bool,
}

impl LoopStats {
    /// 99th percentile of the wake-up jitter \[us\].
    pub fn jitter_p99_us(&self) -> f64 {
        self.jitter.p99
    }

    /// 99th percentile of the compute time \[us\].
    pub fn compute_p99_us(&self) -> f64 {
        self.compute.p99
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_samples() {
        let mut h = Histogram::default();
        for i in 0..1000u64 {
            h.record(i * 1000 + 500); // 0.5 us .. 999.5 us
        }
        let p = h.percentiles();
        assert_eq!((p.p50, p.p99, p.p999), (499.0, 989.0, 998.0));
        assert!((p.max - 999.5).abs() < 1e-9);
        h.record(50_000_000);
        assert_eq!(h.percentiles().max, 50_000.0);
        h.record(u64::MAX / 2);
        assert_eq!(h.total(), 1002);
    }
}
