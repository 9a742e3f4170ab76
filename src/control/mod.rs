//! The control layer: the pure controller step ([`step`]), the bring-up of CANopen drives
//! by SDO ([`bringup`]), the safety state machine
//! ([`safety`]), the outer loop on a shape sensor ([`feedback`]), the loop body
//! ([`core`]), what it shares with the rest of the program ([`link`]: commands, requests,
//! telemetry, configuration swaps) and the settings it keeps ([`params`]), the real-time
//! thread around it ([`realtime`]), loop timing ([`stats`]), the telemetry snapshot
//! ([`telemetry`]), the recording tap ([`tap`]) and the load-bench probe ([`probe`]). The
//! lock-free slots between the thread and the rest of the program are [`crate::sync`].
//!
//! [`Controller`] ([`controller`]) is the API the server and the command line use: it owns
//! the real-time thread, takes commands, stop, reset and configuration swaps, and hands out
//! telemetry, all without blocking the thread. Nothing here imports tokio or axum.

pub mod bringup;
pub mod controller;
pub mod core;
pub mod error;
pub mod feedback;
pub mod link;
pub mod params;
pub mod probe;
pub mod realtime;
pub mod request;
pub mod safety;
pub mod stats;
pub mod step;
pub mod tap;
pub mod telemetry;

pub use controller::{Controller, StartOptions};
pub use core::ControlCore;
pub use error::ControlError;
pub use link::Link;
pub use params::Params;
pub use probe::Probe;
pub use request::Request;
pub use safety::{FaultKind, FaultList, FaultRecord, State};
pub use stats::{LoopStats, Percentiles, WaitMode};
pub use step::Command;
pub use telemetry::Telemetry;
