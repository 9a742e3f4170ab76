//! What the real-time thread shares with the rest of the program ([`Link`]): the
//! operator's latest command and the telemetry snapshot in single-slot seqlocks
//! ([`SeqLock`]), the operator's requests ([`Request`]: stop, reset, clutch, shutdown) on a
//! bounded ring in the order posted, each marked with the command version it followed (the
//! producers take turns on a mutex the real-time thread never touches), a new
//! configuration built and boxed ([`Pending`]) through a [`BoxSlot`] and the old one back
//! the same way, and a shape tracker's latest sample.

use super::bringup::DrivesReport;
use super::params::Params;
use super::probe::Probe;
use super::request::{Posted, REQUEST_QUEUE, Request};
use super::step::Command;
use super::tap::TapProducer;
use super::telemetry::Telemetry;
use crate::model::{Model, Q, SensorSample};
use crate::sync::{BoxSlot, RingConsumer, RingProducer, SeqLock, ring};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

/// A configuration built off the real-time thread, waiting for a cycle boundary.
pub struct Pending {
    /// The new model.
    pub model: Model,
    /// Its settings.
    pub params: Params,
}

/// What the real-time thread shares with everything else: lock-free single slots only.
pub struct Link {
    /// Latest operator command (latest wins).
    pub command: SeqLock<Command>,
    /// Pending requests in the order posted (producers take turns on the mutex; the
    /// real-time thread holds the consuming end and never locks).
    requests: Mutex<RingProducer<Posted>>,
    /// The safe requests ([`Request::is_safe`]) posted while the queue was full, as bits:
    /// applied after the queue's, never lost.
    pub(super) overflow: AtomicU32,
    /// Latest telemetry snapshot.
    pub telemetry: SeqLock<Telemetry>,
    /// Every drive's bring-up, identity and NMT state, written when it changes.
    pub drives: SeqLock<DrivesReport>,
    /// A configuration waiting to be applied.
    pub pending: BoxSlot<Pending>,
    /// The configuration a swap replaced, to be freed off the real-time thread.
    pub retired: BoxSlot<Pending>,
    /// An optional measurement probe (load benches): set once, never removed.
    pub probe: OnceLock<Arc<Probe>>,
    /// The recording tap's producing end, put here once by a recorder and taken by the
    /// real-time thread at its next cycle (kept in its box: nothing is freed there).
    pub tap: BoxSlot<TapProducer>,
    /// The latest sample of a shape sensor client (a tracker over WebSocket).
    pub(super) sensor: SeqLock<TrackerSample>,
    /// Serialises the writers of `sensor` (only they lock).
    sensor_writer: Mutex<u64>,
    /// The tracker session the operator dropped (0: none): its samples are ignored.
    pub(super) sensor_dropped: AtomicU64,
}

/// A tracker's sample as posted: its q, its time, and the session it came from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct TrackerSample {
    /// The sample.
    pub(super) sample: SensorSample,
    /// The sending session (a new one restarts the check that `t` increases).
    pub(super) session: u64,
}

impl Link {
    /// A link whose telemetry starts at `telemetry` and whose tracker slot holds `no_sample`
    /// (a sample of the design's shape, numbered 0: none yet), and the consuming end of its
    /// request queue, for the real-time thread.
    pub fn new(telemetry: Telemetry, no_sample: SensorSample) -> (Arc<Link>, RingConsumer<Posted>) {
        let (producer, requests) = ring(REQUEST_QUEUE);
        let link = Arc::new(Link {
            command: SeqLock::new(Command::new([0.0; 2], None, 0)),
            requests: Mutex::new(producer),
            overflow: AtomicU32::new(0),
            telemetry: SeqLock::new(telemetry),
            drives: SeqLock::new(DrivesReport::default()),
            pending: BoxSlot::default(),
            retired: BoxSlot::default(),
            probe: OnceLock::new(),
            tap: BoxSlot::default(),
            sensor: SeqLock::new(TrackerSample { sample: no_sample, session: 0 }),
            sensor_writer: Mutex::new(0),
            sensor_dropped: AtomicU64::new(0),
        });
        (link, requests)
    }

    /// Post a command (latest wins).
    pub fn command(&self, c: Command) {
        self.command.write(&c);
    }

    /// Post a request; it applies at the next cycle after everything posted before it.
    /// False only when the queue is full and the request is not a safe one (a reset or a
    /// clutch in: the caller says so); stop, shutdown and clutch out are never refused.
    pub fn request(&self, r: Request) -> bool {
        let mut q = self.requests.lock().unwrap_or_else(|e| e.into_inner());
        // The version is read under the lock, so the queue's order is the versions' order.
        if q.push(&Posted { request: r, after_version: self.command.version() }) {
            return true;
        }
        drop(q);
        if r.is_safe() {
            self.overflow.fetch_or(r.bit(), Ordering::AcqRel);
        }
        r.is_safe()
    }

    /// Post a shape sensor sample `q` taken at the sender's time `t` \[s\] (off the real-time
    /// thread; writers queue on a mutex, the controller reads lock-free).
    /// `session` names the sender (each sender's `t` must increase; see [`ControlCore`](super::ControlCore)).
    pub fn post_sensor(&self, q: Q, t: f64, session: u64) {
        let mut n = self.sensor_writer.lock().unwrap_or_else(|e| e.into_inner());
        *n += 1;
        self.sensor.write(&TrackerSample { sample: SensorSample { q, t, seq: *n }, session });
    }

    /// The operator dropped tracker `session`: its samples are ignored from the next cycle
    /// and the correction they built is taken away (the targets move back at the rate limit).
    pub fn drop_sensor(&self, session: u64) {
        self.sensor_dropped.store(session, Ordering::Release);
    }

    /// Latest telemetry.
    pub fn telemetry(&self) -> Telemetry {
        self.telemetry.read()
    }
}
