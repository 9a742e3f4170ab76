//! Configuration, and nothing else. The rooms, base first:
//!
//! - [`keys`]: every key's path, unit, range and default, in one table that validation,
//!   the defaults, the reference and the dashboard read; [`reference`](mod@reference) renders it;
//! - `error.rs`: [`ConfigIssue`] (a bad value by its key path) and [`ConfigError`];
//! - `schema.rs`: the serde structs of the TOML document (each rejects unknown keys), the
//!   enums of its words, and the defaults of the optional keys, taken from the table;
//! - `queries.rs`: what a configuration says about its design (spatial, sections, each
//!   tendon's drive after its overrides ([`Config::drive_params`]), buses and their load);
//! - [`validate`]: the one [`Config::validate`] used by the loader, the command line and
//!   `PUT /api/config`: every bad value is reported with its key path
//!   (`manipulator.tendons[1].stiffness`). The mechanics it checks against (D's rank) live
//!   in [`crate::model`], the CAN bus load in [`crate::can::timing`];
//! - `load.rs`: the loaders (a TOML file, TOML or JSON text), with line-numbered parse
//!   errors and every missing key of a JSON document named;
//! - [`persist`]: writing an accepted change back into the TOML file.

mod error;
mod key_kinds;
pub mod keys;
mod load;
pub mod persist;
mod queries;
pub mod reference;
mod schema;
pub mod validate;

pub use error::{ConfigError, ConfigIssue};
pub use keys::{MAX_SECTIONS, MAX_TENDONS};
pub use load::DEFAULT_TOML;
pub use schema::{
    AxialStrain, CanBackend, CanConfig, Config, ControllerConfig, DriveConfig, FeedbackMode, Homing, ManipulatorConfig,
    Position, ResolverKind, Ros2Config, SectionConfig, ServerConfig, SimulationConfig, TendonConfig,
};
