//! The two ways a command fails, which map to the exit codes.

/// A failure that decides the exit code.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input (exit 2): the message names the problem and what to do.
    #[error("{0}")]
    BadInput(String),
    /// The run completed but failed its goal (exit 1); the artifact is written.
    #[error("{0}")]
    GoalFailed(String),
}

/// A bad-input error (exit code 2).
pub fn bad_input(msg: impl Into<String>) -> anyhow::Error {
    CliError::BadInput(msg.into()).into()
}

/// A failed-goal error (exit code 1).
pub fn goal_failed(msg: impl Into<String>) -> anyhow::Error {
    CliError::GoalFailed(msg.into()).into()
}
