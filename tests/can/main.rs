//! The CAN layer's integration tests, one binary: the CiA 301 / 402 codec against
//! hand-written bytes, the virtual bus and the simulated drives, the drives as CANopen
//! slaves brought up by SDO (`slave`), several buses, and the allocation-free hot path. One module per concern; the shared helpers are
//! `tests/common/` (see its docs). Real SocketCAN is the `vcan` binary.

#[path = "../common/mod.rs"]
mod common;

// The counting allocator (per thread: a test counts only its own thread), for `alloc`.
#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

mod alloc;
mod buses;
mod protocol;
mod slave;
mod virtual_bus;
