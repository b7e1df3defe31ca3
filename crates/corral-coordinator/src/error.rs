use thiserror::Error;

/// Errors that stop the coordinator.
#[derive(Debug, Error)]
pub enum CoordinatorError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] corral_bus::BusError),
    /// The configuration is unusable.
    #[error("invalid coordinator configuration: {0}")]
    Config(String),
    /// The collection plan is unusable; `line` is 1-based (0 when the problem is not on one line).
    #[error("plan {origin}, line {line}: {message}")]
    Plan {
        /// Where the plan came from (a path, or `<inline>`).
        origin: String,
        /// Line of the offending entry.
        line: usize,
        /// The rule broken.
        message: String,
    },
    /// The operator registry file is unreadable or invalid, or could not be written.
    #[error("operator registry {path}: {message}")]
    RegistryFile {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong, with the line of the offending entry where there is one.
        message: String,
    },
    /// The plan file could not be read.
    #[error("while reading plan file {path}: {source}")]
    PlanRead {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The durable state (SQLite) failed.
    #[error("state store {path}: while {doing}: {source}")]
    Store {
        /// Database file, or `:memory:`.
        path: String,
        /// What the coordinator was doing.
        doing: &'static str,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// The state store holds something this coordinator cannot use.
    #[error("state store {path}: {message}")]
    StoreContent {
        /// Database file, or `:memory:`.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// The dashboard could not listen on its address.
    #[error("dashboard cannot listen on {addr}: {source}")]
    Dashboard {
        /// Configured address.
        addr: std::net::SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// No randomness for a token salt.
    #[error("the OS gave no random bytes for a token salt: {0}")]
    Random(String),
}

impl From<corral_plan::PlanError> for CoordinatorError {
    fn from(e: corral_plan::PlanError) -> CoordinatorError {
        match e {
            corral_plan::PlanError::Invalid {
                origin,
                line,
                message,
            } => CoordinatorError::Plan {
                origin,
                line,
                message,
            },
        }
    }
}
