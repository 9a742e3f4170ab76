//! What can be wrong with a configuration: one [`ConfigIssue`] per bad value, named by its
//! key path, and the [`ConfigError`] the loaders and [`super::Config::validate`] return.

use serde::Serialize;
use std::fmt;

/// One problem with a configuration, named by its key path.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
#[schemars(extend("additionalProperties" = false))]
pub struct ConfigIssue {
    /// Key path of the bad value, e.g. `manipulator.tendons[1].stiffness`.
    pub path: String,
    /// What is wrong with it.
    pub message: String,
}

impl fmt::Display for ConfigIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.path.is_empty() { write!(f, "{}", self.message) } else { write!(f, "{}: {}", self.path, self.message) }
    }
}

/// A configuration that could not be read or did not validate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The document does not parse or has the wrong shape (unknown key, wrong type).
    #[error("{0}")]
    Parse(ConfigIssue),
    /// The document parses but some values are out of range or inconsistent.
    #[error("{}", .0.iter().map(|i| i.to_string()).collect::<Vec<_>>().join("; "))]
    Invalid(Vec<ConfigIssue>),
    /// The file could not be read.
    #[error("{0}")]
    Io(String),
}

impl ConfigError {
    /// Every issue, each with its key path.
    pub fn issues(&self) -> Vec<ConfigIssue> {
        match self {
            ConfigError::Parse(i) => vec![i.clone()],
            ConfigError::Invalid(v) => v.clone(),
            ConfigError::Io(m) => vec![ConfigIssue { path: String::new(), message: m.clone() }],
        }
    }
}

/// An issue at `path`.
pub(crate) fn issue(path: impl Into<String>, message: impl Into<String>) -> ConfigIssue {
    ConfigIssue { path: path.into(), message: message.into() }
}
