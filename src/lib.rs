//! tendon-teleop: real-time teleoperation of tendon-driven continuum manipulators,
//! after Camarillo et al., "Mechanics Modeling of Tendon-Driven Continuum Manipulators"
//! (IEEE T-RO 24(6), 2008).
//!
//! The rooms, base first; a module imports only those above it in this list:
//! - [`config`]: the TOML/JSON configuration and its one `validate()`;
//! - [`model`]: pure mechanics: input filter (35), mechanics (27)-(30), tension resolvers,
//!   forward kinematics with slack, what a measurement is;
//! - [`sync`]: the lock-free slots between threads;
//! - [`wire`]: every JSON shape users see;
//! - [`can`]: CAN frames, CiA 402 encoding, the bus trait, SocketCAN and virtual buses;
//! - [`sim`]: the simulated plant: drives, catheter, the virtual rig, the mock-drives process;
//! - [`control`]: the controller step, the safety state machine, the real-time thread;
//! - [`record`]: MCAP recording of the loop, reading, replay and CSV export;
//! - [`lab`]: the lab's experiments in simulated time (identification, tracking) and
//!   their plots;
//! - [`server`]: the axum app (WebSocket, REST, metrics, dashboard);
//! - [`cli`]: the subcommands, each its flags turned into calls of the rooms above.

#![warn(missing_docs)]

pub mod can;
pub mod cli;
pub mod config;
pub mod control;
pub mod lab;
pub mod model;
pub mod record;
pub mod ros2;
pub mod server;
pub mod sim;
pub mod sync;
pub mod wire;

pub use config::{Config, ConfigError, ConfigIssue, ResolverKind};
pub use control::{Controller, State, Telemetry};
pub use model::{Manipulator, Model, Q, Solution};
pub use wire::Command;
