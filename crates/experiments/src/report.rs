//! Where the experiments report: progress of long work, the tables and
//! summaries a reader looks at, and the one machine-readable summary of a
//! command. The library never prints; a front end passes a [`Reporter`]
//! (the command line's terminal or JSON reporter, [`Quiet`] for tests and
//! bindings).

/// The observer of an experiment.
pub trait Reporter: Sync {
    /// One line of a table or summary for a reader.
    fn line(&self, text: &str);
    /// Something the reader should know although the command succeeds (a
    /// checkpoint that could not be written, say).
    fn warning(&self, text: &str) {
        self.line(text);
    }
    /// Whether [`Reporter::line`] shows anything (callers skip building
    /// tables nobody reads).
    fn wants_lines(&self) -> bool {
        true
    }
    /// The machine-readable summary of the command (the artifact written, or
    /// a digest of it), once at its end.
    fn summary(&self, _value: &serde_json::Value) {}
    /// Long work of `total` units starts; the handle advances it.
    fn progress(&self, _label: &str, _total: u64) -> Box<dyn Progress> {
        Box::new(NoProgress)
    }
}

/// The progress of one long job.
pub trait Progress: Send + Sync {
    /// One unit done; `message` names it.
    fn advance(&self, message: &str);
    /// `more` units were added to the job (retries found on the way).
    fn extend(&self, _more: u64) {}
    /// The job is over.
    fn finish(&self) {}
}

/// Reports nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Quiet;

impl Reporter for Quiet {
    fn line(&self, _text: &str) {}
    fn wants_lines(&self) -> bool {
        false
    }
}

struct NoProgress;

impl Progress for NoProgress {
    fn advance(&self, _message: &str) {}
}
