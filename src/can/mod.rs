//! The CAN layer: CiA 402 drives in cyclic synchronous position mode.
//!
//! What it owns:
//! - [`frame`]: the `Copy` [`CanFrame`] and the candump `-L` log line ([`CandumpLine`]).
//! - [`cia402`]: pure CANopen / CiA 402 encoding and decoding (NMT, SYNC, SDO, PDOs,
//!   heartbeat, EMCY, statusword and controlword).
//! - [`bus`]: the one [`CanBus`] trait, its `Copy` [`BusError`], and [`LoggedBus`].
//! - [`od`]: the object dictionary's vocabulary and [`od::MASTER_OBJECTS`], every object the bring-up uses.
//! - [`eds`]: EDS files (CiA 306), read ([`eds::Eds`]) and checked against the objects the master uses ([`eds::check`]).
//! - [`sdo`]: the SDO client, expedited and segmented, upload and download ([`sdo::Transfer`]).
//! - [`multi`]: several buses behind one [`CanBus`], routed by node id ([`MultiBus`]).
//! - [`virtual_bus`]: the in-process bus ([`VirtualBus`], one [`VirtualNode`] per node).
//! - [`socketcan_bus`]: Linux SocketCAN ([`SocketCanBus`]).
//!
//! Protocol and transport only: the simulated drives that answer on a bus live in `sim/`.
//!
//! What the real-time path must never do here: block, allocate, or take a lock that
//! another thread may hold. Every call the control thread makes (`CanBus::send`,
//! `CanBus::try_recv`, the `cia402` encoders and [`cia402::decode`]) works on stack
//! values; queues are fixed rings whose overflow is counted, never grown. Nothing in this
//! module imports tokio or axum.

pub mod bus;
pub mod cia402;
pub mod eds;
pub mod frame;
pub mod multi;
pub mod od;
pub mod sdo;
pub mod socketcan_bus;
pub mod timing;
pub mod virtual_bus;

pub use bus::{BusError, CanBus, Direction, LogRecord, LoggedBus};
pub use cia402::{DecodeError, DriveState, Message, NmtCommand, NmtState};
pub use frame::{CanFrame, CandumpError, CandumpLine, FrameError};
pub use multi::{MAX_BUSES, MultiBus};
pub use socketcan_bus::SocketCanBus;
pub use timing::{MAX_BUS_LOAD, bus_load, frame_bits};
pub use virtual_bus::{NodeControl, VirtualBus, VirtualNode};
