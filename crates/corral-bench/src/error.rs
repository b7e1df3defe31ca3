//! The one error type of the benchmarks, and the `context` helper their steps use.

use std::error::Error as StdError;
use std::fmt::Display;

/// A benchmark could not run to its end.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// Its options are unusable, or a baseline gave an unexpected result.
    #[error("{0}")]
    Invalid(String),
    /// A step failed; `what` says which.
    #[error("{what}")]
    Step {
        /// The step.
        what: String,
        /// Why.
        #[source]
        source: Box<dyn StdError + Send + Sync>,
    },
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The in-process stack failed.
    #[error(transparent)]
    Stack(#[from] corral_stack::StackError),
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] corral_bus::BusError),
    /// The simulation failed.
    #[error(transparent)]
    Sim(#[from] corral_sim::SimError),
    /// Encoding, decoding or authenticating a message failed.
    #[error(transparent)]
    Wire(#[from] corral_wire::WireError),
    /// Signing or verifying failed.
    #[error(transparent)]
    Auth(#[from] corral_wire::auth::AuthError),
    /// The dataset failed.
    #[error(transparent)]
    Dataset(#[from] corral_dataset::DatasetError),
    /// The coordinator failed.
    #[error(transparent)]
    Coordinator(#[from] corral_coordinator::CoordinatorError),
    /// An operator client failed.
    #[error(transparent)]
    Teleop(#[from] corral_teleop::TeleopError),
    /// Training failed.
    #[error(transparent)]
    Bc(#[from] corral_bc::BcError),
    /// The web gateway failed.
    #[error(transparent)]
    Gateway(#[from] corral_gateway::GatewayError),
    /// The teleop client's driver stopped taking input.
    #[error("the client driver stopped")]
    DriverGone,
    /// Exporting failed.
    #[error(transparent)]
    Export(#[from] corral_export::ExportError),
}

/// Names the step a failure happened in, as the binary's `anyhow` context does.
pub trait Context<T> {
    /// Wraps the error as a [`BenchError::Step`] named `what`.
    fn context(self, what: impl Display) -> Result<T, BenchError>;
    /// The same, with the name computed only on failure.
    fn with_context<D: Display>(self, what: impl FnOnce() -> D) -> Result<T, BenchError>;
}

impl<T, E: StdError + Send + Sync + 'static> Context<T> for Result<T, E> {
    fn context(self, what: impl Display) -> Result<T, BenchError> {
        self.map_err(|e| BenchError::Step {
            what: what.to_string(),
            source: Box::new(e),
        })
    }

    fn with_context<D: Display>(self, what: impl FnOnce() -> D) -> Result<T, BenchError> {
        self.map_err(|e| BenchError::Step {
            what: what().to_string(),
            source: Box::new(e),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, what: impl Display) -> Result<T, BenchError> {
        self.ok_or_else(|| BenchError::Invalid(what.to_string()))
    }

    fn with_context<D: Display>(self, what: impl FnOnce() -> D) -> Result<T, BenchError> {
        self.ok_or_else(|| BenchError::Invalid(what().to_string()))
    }
}

impl<T> From<tokio::sync::mpsc::error::SendError<T>> for BenchError {
    fn from(_: tokio::sync::mpsc::error::SendError<T>) -> Self {
        BenchError::DriverGone
    }
}
