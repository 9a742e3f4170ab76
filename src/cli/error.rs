//! Why a subcommand stopped, and its exit code.

use crate::config::ConfigIssue;
use crate::lab::LabError;
use std::path::PathBuf;

/// Why a subcommand stopped.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// The user's mistake: a bad flag value, a missing or unreadable input file (exit 2).
    #[error("{0}")]
    Usage(String),
    /// An invalid configuration file: its path and every issue, by key path (exit 2).
    #[error("{}: invalid configuration:\n  {}", path.display(), issues.iter().map(|i| i.to_string()).collect::<Vec<_>>().join("\n  "))]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong in it.
        issues: Vec<ConfigIssue>,
    },
    /// The work failed: the bus, the controller, the server, writing output (exit 1).
    #[error("{0}")]
    Failed(String),
    /// A comparison found differences (`replay`): said on stderr, exit 1.
    #[error("{0}")]
    Differs(String),
    /// Standard output was closed by its reader (`| head`): not an error (exit 0, silent).
    #[error("standard output closed")]
    OutputClosed,
}

impl CliError {
    /// The process exit code: 2 for the user's mistakes, 1 for failures.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Usage(_) | CliError::Config { .. } => 2,
            CliError::Failed(_) | CliError::Differs(_) => 1,
            CliError::OutputClosed => 0,
        }
    }

    /// A failure with context: `"{what}: {error}"`.
    pub fn failed(what: impl std::fmt::Display, e: impl std::fmt::Display) -> CliError {
        CliError::Failed(format!("{what}: {e}"))
    }
}

impl From<std::io::Error> for CliError {
    fn from(e: std::io::Error) -> Self {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            return CliError::OutputClosed;
        }
        CliError::Failed(format!("I/O error: {e}"))
    }
}

impl From<LabError> for CliError {
    /// The caller's input is the user's mistake (exit 2); a run that failed is a failure.
    fn from(e: LabError) -> Self {
        match e {
            LabError::Input(m) => CliError::Usage(m),
            LabError::Failed(m) => CliError::Failed(m),
        }
    }
}
