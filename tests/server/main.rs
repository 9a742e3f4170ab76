//! The server's integration tests, one binary: REST and `/ws` against the in-process
//! server of `tests/common/server.rs` (`support`), bad input, hostile clients, the sensor
//! role, task space over the network, configuration integrity and persistence, and
//! `serve` end to end through the real binary. One module per concern; the shared helpers
//! are `tests/common/` (see its docs).

#[path = "../common/mod.rs"]
mod common;
#[path = "../common/server.rs"]
mod support;

mod bad_input;
mod config_integrity;
mod config_persist;
mod hostile;
mod rest;
mod schemas;
mod sensor;
mod serve_e2e;
mod task_space;
mod ws;
