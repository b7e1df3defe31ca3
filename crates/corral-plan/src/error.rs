use thiserror::Error;

/// Why a collection plan is unusable.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum PlanError {
    /// A rule broken; `line` is 1-based (0 when the problem is not on one line).
    #[error("plan {origin}, line {line}: {message}")]
    Invalid {
        /// Where the plan came from (a path, or `<inline>`).
        origin: String,
        /// Line of the offending entry.
        line: usize,
        /// The rule broken.
        message: String,
    },
}
