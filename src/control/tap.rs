//! The recording tap: what the real-time thread hands a recorder, every cycle, without
//! waiting on it. Four preallocated single-producer rings ([`crate::sync::ring`]): each
//! cycle's telemetry snapshot, every CAN frame sent and received, every operator command
//! the cycle took, and events (state changes, new faults, operator requests, configuration
//! swaps). The controller owns the producing end ([`TapProducer`]); a recorder owns the
//! consuming end ([`TapConsumer`]) and writes the file on its own thread.
//!
//! Real-time rules: while recording is off the thread only reads one atomic flag per
//! cycle; while on, each record is one copy into a free slot, and a full ring drops the
//! record and counts it. Nothing here allocates, locks or makes a system call after
//! [`tap`] built the rings.

use super::safety::{FaultRecord, State};
use super::telemetry::Telemetry;
use crate::can::{CanFrame, Direction};
use crate::sync::{RingConsumer, RingProducer, ring};
use crate::wire::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// One cycle: the loop's clock and its telemetry snapshot (`telemetry.seq` is the cycle).
#[derive(Clone, Copy, Debug)]
pub struct CycleRecord {
    /// The loop's clock at the cycle [ns since the controller started].
    pub now_ns: u64,
    /// The snapshot published at the end of the cycle.
    pub telemetry: Telemetry,
}

/// One CAN frame as the controller sent or received it.
#[derive(Clone, Copy, Debug)]
pub struct FrameRecord {
    /// The cycle in which it went out or was taken from the bus.
    pub cycle: u64,
    /// Bus index (0 for a single bus).
    pub bus: u8,
    /// Sent or received.
    pub dir: Direction,
    /// The frame.
    pub frame: CanFrame,
}

/// An operator command the cycle took from the command slot.
#[derive(Clone, Copy, Debug)]
pub struct CommandRecord {
    /// The cycle that read it (a replay posts it just before this cycle).
    pub cycle: u64,
    /// The command.
    pub command: Command,
}

/// What happened, for the `/event` channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EventKind {
    /// The controller's state changed.
    State {
        /// Before.
        from: State,
        /// After.
        to: State,
    },
    /// A fault was raised.
    Fault(FaultRecord),
    /// An operator request taken this cycle, in the order posted; true when it was posted
    /// before the command this cycle read (and so applies before it).
    Request(super::request::Request, bool),
    /// A new configuration took effect at this cycle.
    ConfigApplied,
    /// A drive was brought up by SDO: its identity, position and homing offset.
    DriveUp {
        /// Node id.
        node: u8,
        /// What it reported of itself.
        identity: super::bringup::Identity,
        /// Position actual at bring-up \[counts\].
        position: i32,
        /// The homing offset in force \[counts\].
        homing_offset: i32,
    },
}

/// An event with its cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EventRecord {
    /// The cycle.
    pub cycle: u64,
    /// What happened.
    pub kind: EventKind,
}

/// Ring sizes: two seconds of cycles at 1 kHz, and room for the frames and events of as many.
pub const CYCLES: usize = 2048;
/// Frames: 2 048 cycles of 16 drives' RPDO1 and TPDO1, their SYNCs and more.
pub const FRAMES: usize = 1 << 16;
/// Commands: at most one per cycle.
pub const COMMANDS: usize = 2048;
/// Events.
pub const EVENTS: usize = 1024;

/// What both ends see: whether recording is on.
#[derive(Debug, Default)]
pub struct TapFlag {
    on: AtomicBool,
}

impl TapFlag {
    /// Turn recording on or off (the next cycle sees it).
    pub fn set(&self, on: bool) {
        self.on.store(on, Ordering::Release);
    }

    /// Whether recording is on.
    pub fn is_on(&self) -> bool {
        self.on.load(Ordering::Acquire)
    }
}

/// The controller's end.
pub struct TapProducer {
    flag: Arc<TapFlag>,
    cycles: RingProducer<CycleRecord>,
    frames: RingProducer<FrameRecord>,
    commands: RingProducer<CommandRecord>,
    events: RingProducer<EventRecord>,
    /// Recording was on in the latest cycle (records are taken for whole cycles only).
    pub(super) on: bool,
}

/// The recorder's end.
pub struct TapConsumer {
    /// Shared on/off flag.
    pub flag: Arc<TapFlag>,
    /// Each cycle, in order.
    pub cycles: RingConsumer<CycleRecord>,
    /// Every frame, in order.
    pub frames: RingConsumer<FrameRecord>,
    /// Every command taken, in order.
    pub commands: RingConsumer<CommandRecord>,
    /// Events, in order.
    pub events: RingConsumer<EventRecord>,
}

impl TapConsumer {
    /// Records the controller could not hand over (a ring was full), all rings together.
    pub fn dropped(&self) -> u64 {
        self.cycles.dropped() + self.frames.dropped() + self.commands.dropped() + self.events.dropped()
    }
}

/// Build the rings (the only allocation) and return both ends, recording off.
pub fn tap() -> (TapProducer, TapConsumer) {
    let flag = Arc::new(TapFlag::default());
    let (cp, cc) = ring(CYCLES);
    let (fp, fc) = ring(FRAMES);
    let (mp, mc) = ring(COMMANDS);
    let (ep, ec) = ring(EVENTS);
    (
        TapProducer { flag: flag.clone(), cycles: cp, frames: fp, commands: mp, events: ep, on: false },
        TapConsumer { flag, cycles: cc, frames: fc, commands: mc, events: ec },
    )
}

impl TapProducer {
    /// True when every ring has room for at least one more cycle's records (a replay
    /// that is not real-time waits for this instead of dropping).
    pub fn has_room(&self) -> bool {
        self.cycles.room() >= 2 && self.frames.room() >= 256 && self.commands.room() >= 2 && self.events.room() >= 64
    }

    /// The shared on/off flag.
    pub fn flag(&self) -> &Arc<TapFlag> {
        &self.flag
    }

    /// At the start of a cycle: read the flag once; records of this cycle follow it.
    pub(super) fn begin(&mut self) -> bool {
        self.on = self.flag.is_on();
        self.on
    }

    pub(super) fn frame(&mut self, cycle: u64, bus: usize, dir: Direction, frame: &CanFrame) {
        if self.on {
            self.frames.push(&FrameRecord { cycle, bus: bus as u8, dir, frame: *frame });
        }
    }

    pub(super) fn command(&mut self, cycle: u64, command: &Command) {
        if self.on {
            self.commands.push(&CommandRecord { cycle, command: *command });
        }
    }

    pub(super) fn event(&mut self, cycle: u64, kind: EventKind) {
        if self.on {
            self.events.push(&EventRecord { cycle, kind });
        }
    }

    pub(super) fn cycle(&mut self, now_ns: u64, telemetry: &Telemetry) {
        if self.on {
            self.cycles.push(&CycleRecord { now_ns, telemetry: *telemetry });
        }
    }
}
