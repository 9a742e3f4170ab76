//! Real SocketCAN on a kernel's `vcan0`, one binary built only with the feature
//! `vcan-tests` (`required-features` in Cargo.toml): the SocketCAN backend (`socketcan`),
//! `mock-drives` with `serve` end to end (`server`), and the CANopen master against drives
//! emulated on the Python `canopen` package, an independent stack (`canopen`).
//! `scripts/vcan-vm-test.sh` runs it in a QEMU micro-VM; on a Linux host with vcan: `sudo
//! scripts/vcan-up.sh && cargo test --features vcan-tests --test vcan`.
//!
//! Every test of every module takes [`common::lock`]: every socket on `vcan0` sees every
//! other socket's frames, so no two tests of this binary may overlap.

#[path = "../common/mod.rs"]
mod common;

mod canopen;
mod server;
mod socketcan;
