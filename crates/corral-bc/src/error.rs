//! [`BcError`]: everything that can go wrong while selecting data, training, saving, loading or
//! evaluating a policy.

use std::path::PathBuf;

/// Errors of the behaviour-cloning crate.
#[derive(Debug, thiserror::Error)]
pub enum BcError {
    /// Reading or writing a dataset failed.
    #[error(transparent)]
    Dataset(#[from] corral_dataset::DatasetError),
    /// The simulator refused a configuration or an action.
    #[error(transparent)]
    Sim(#[from] corral_sim::SimError),
    /// A tensor operation failed (shapes, dtypes, safetensors encoding).
    #[error("tensor operation failed: {0}")]
    Tensor(#[from] candle_core::Error),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// A policy directory is missing a file, or holds something this version cannot use.
    #[error("{} is not a usable policy: {reason}", path.display())]
    BadPolicy {
        /// The policy directory (or the file in it that is wrong).
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A `--filter` or `--augment` argument, or another option, does not parse or is out of
    /// range.
    #[error("invalid option: {0}")]
    InvalidOption(String),
    /// The selection left nothing to train on, or mixes what one policy cannot learn.
    #[error("cannot train: {0}")]
    NoData(String),
    /// The episodes selected for training disagree with each other (task, embodiment, state
    /// layout, action space).
    #[error("episode {episode_id}: {reason}")]
    Inconsistent {
        /// The first episode that disagrees.
        episode_id: String,
        /// How it disagrees.
        reason: String,
    },
    /// Training diverged (a non-finite loss).
    #[error("training diverged: loss {loss} at epoch {epoch}")]
    Diverged {
        /// The loss value.
        loss: f64,
        /// The epoch, from 1.
        epoch: usize,
    },
    /// Writing a report (chart) failed.
    #[error("cannot draw the report: {0}")]
    Report(String),
}

impl BcError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        BcError::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn bad_policy(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        BcError::BadPolicy {
            path: path.into(),
            reason: reason.into(),
        }
    }
}
