//! End-to-end tests of the `mock-drives` and `serve` subcommands over a real kernel's
//! `vcan0` (feature `vcan-tests`; run by `scripts/vcan-vm-test.sh` in the QEMU micro-VM).
//!
//! Room reserved, deliberately empty for now: these need the `mock-drives` subcommand
//! (the simulated drives on a SocketCAN interface) and `serve --bus socketcan:vcan0`,
//! which are being written elsewhere. What goes here: spawn `mock-drives --iface vcan0`
//! and `serve` on vcan0 as child processes (the binary is `env!("CARGO_BIN_EXE_tendon-teleop")`;
//! the VM script copies it into the initramfs next to the test binaries), drive the
//! server's HTTP/WebSocket API through enable, a commanded motion and a drive fault, and
//! check the CAN traffic with a third socket. Serialise with a lock like
//! `tests/vcan_socketcan.rs`: every socket on vcan0 sees every frame.

#![cfg(feature = "vcan-tests")]
