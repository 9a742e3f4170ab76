//! Why the controller cannot start or take a configuration ([`ControlError`]).

use crate::config::ConfigError;
use crate::model::ResolveError;

/// Why the controller cannot start or take a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// The configuration does not validate.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The model cannot be built for this configuration (e.g. resolver and design do not fit).
    #[error("cannot build the model: {0}")]
    Model(ResolveError),
    /// The change needs the drives disabled: tendon count, node ids or control rate differ;
    /// they stay enabled until shutdown, so it takes a restart with the new file.
    #[error(
        "configuration conflict: {0} cannot change while the controller runs (its drives stay enabled until \
         shutdown): restart with the new configuration file"
    )]
    Conflict(&'static str),
    /// The real-time thread could not be started.
    #[error("cannot start the control thread: {0}")]
    Thread(String),
}
