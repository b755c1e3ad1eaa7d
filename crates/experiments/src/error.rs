//! The one error type of the experiments. Two variants decide what a caller
//! does next: [`Error::BadInput`] (fix the input and rerun) and
//! [`Error::GoalFailed`] (the run completed, its artifact is written, but the
//! default controller missed the experiment's goal); the others wrap the
//! failure of a layer below.

/// A failed experiment call.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad input: the message names the problem and what to do.
    #[error("{0}")]
    BadInput(String),
    /// The run completed but failed its goal; the artifact is written.
    #[error("{0}")]
    GoalFailed(String),
    /// A file could not be read, written or renamed.
    #[error("{context}: {source}")]
    Io {
        /// What was being done, with the path.
        context: String,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A value could not be serialised to JSON.
    #[error("serialising JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// A figure could not be drawn or rendered.
    #[error("figure: {0}")]
    Figure(String),
    /// The robot model refused its parameters.
    #[error(transparent)]
    Robot(#[from] biped5::Error),
    /// The hybrid-system layer refused an input.
    #[error(transparent)]
    Hybrid(#[from] hybrid_core::Error),
    /// The collocation solver refused its settings or problem.
    #[error(transparent)]
    Collocation(#[from] collocation::Error),
    /// The DDP solver refused its settings or problem.
    #[error(transparent)]
    Ddp(#[from] ddp::Error),
    /// A controller could not be built.
    #[error(transparent)]
    Controller(#[from] controller::Error),
    /// The simulator refused its settings.
    #[error(transparent)]
    Sim(#[from] sim::Error),
}

/// The result of an experiment call.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A bad-input error.
pub fn bad_input(msg: impl Into<String>) -> Error {
    Error::BadInput(msg.into())
}

/// A failed-goal error.
pub fn goal_failed(msg: impl Into<String>) -> Error {
    Error::GoalFailed(msg.into())
}

/// Names the operation on an I/O error.
pub(crate) trait IoContext<T> {
    /// `context()` describes what was being done, with the path.
    fn io_context(self, context: impl FnOnce() -> String) -> Result<T>;
}

impl<T> IoContext<T> for std::io::Result<T> {
    fn io_context(self, context: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|source| Error::Io { context: context(), source })
    }
}
