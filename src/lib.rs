//! tendon-teleop: real-time teleoperation of tendon-driven continuum manipulators,
//! after Camarillo et al., "Mechanics Modeling of Tendon-Driven Continuum Manipulators"
//! (IEEE T-RO 24(6), 2008).
//!
//! Data flows through the modules in this order: [`config`] -> [`model`] (input filter (35),
//! mechanics (27)-(30), tension resolvers, forward kinematics with slack) -> `control`
//! (the real-time thread) -> `can` (CiA 402 drives) ; `server` serves operators and dashboards.

pub mod bench;
pub mod can;
pub mod config;
pub mod control;
pub mod model;
pub mod plot;
pub mod server;
pub mod tools;

pub use config::{Config, ConfigError, ConfigIssue, ResolverKind};
