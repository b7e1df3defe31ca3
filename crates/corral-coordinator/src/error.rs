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
}
