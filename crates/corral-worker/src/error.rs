use std::path::PathBuf;

use thiserror::Error;

/// Errors that stop a worker (per-session problems are logged and end only that session).
#[derive(Debug, Error)]
pub enum WorkerError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] corral_bus::BusError),
    /// The configuration is unusable.
    #[error("invalid worker configuration: {0}")]
    Config(String),
    /// The simulation failed.
    #[error(transparent)]
    Sim(#[from] corral_sim::SimError),
    /// A spool file or directory could not be read or written.
    #[error("spool I/O error on {path}: {source}")]
    Spool {
        /// File or directory.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// A background task of the worker failed (panicked or was cancelled).
    #[error("worker task failed: {0}")]
    Task(String),
}
