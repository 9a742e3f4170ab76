//! Why an experiment or its analysis stopped.

/// Why an experiment or its analysis stopped: the caller's input, or the run itself.
#[derive(Debug, thiserror::Error)]
pub enum LabError {
    /// The caller's input: data that is not physical or too short, a design the experiment
    /// cannot run on, a file that cannot be read or is not what it should be.
    #[error("{0}")]
    Input(String),
    /// The run failed: the rig, the controller, writing an output.
    #[error("{0}")]
    Failed(String),
}

impl LabError {
    /// A failure with context: `"{what}: {error}"`.
    pub fn failed(what: impl std::fmt::Display, e: impl std::fmt::Display) -> LabError {
        LabError::Failed(format!("{what}: {e}"))
    }
}
