use thiserror::Error;

/// Errors of the scripted operator.
#[derive(Debug, Error)]
pub enum BotError {
    /// The client side of the protocol failed (bus, refusal, a reply that did not come).
    #[error(transparent)]
    Teleop(#[from] corral_teleop::TeleopError),
    /// The scripted policy could not be built for the task.
    #[error(transparent)]
    Sim(#[from] corral_sim::SimError),
}

impl From<corral_bus::BusError> for BotError {
    fn from(e: corral_bus::BusError) -> Self {
        BotError::Teleop(e.into())
    }
}
