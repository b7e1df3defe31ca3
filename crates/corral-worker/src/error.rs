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
}
