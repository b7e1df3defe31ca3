use thiserror::Error;

/// Errors of a teleop client.
#[derive(Debug, Error)]
pub enum TeleopError {
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] corral_bus::BusError),
    /// The coordinator refused the operator.
    #[error("join refused: {0}")]
    Refused(String),
    /// The worker or coordinator did not do what the protocol says within the time allowed.
    #[error("{0}")]
    Protocol(String),
    /// The terminal could not be set up, read or drawn to.
    #[error("terminal: {0}")]
    Terminal(std::io::Error),
}
