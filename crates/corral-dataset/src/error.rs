//! The one error type of the crate.

use std::path::PathBuf;

/// Everything that can go wrong writing or reading a dataset.
///
/// Every variant names the file or episode it is about. The message includes the underlying
/// cause, so `to_string()` alone is enough for a log line or a `CommitReply::Failed` reason.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file-system operation failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// File or directory being accessed.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },

    /// The MCAP library refused to write or parse a record.
    #[error("MCAP error in {path}: {source}")]
    Mcap {
        /// Shard file.
        path: PathBuf,
        /// Cause.
        #[source]
        source: mcap::McapError,
    },

    /// The path is not a corral dataset (or shard): no manifest, no MCAP magic, no `dataset`
    /// metadata record, a directory with other files in it, …
    #[error("{path} is not a corral dataset: {reason}")]
    NotADataset {
        /// Path given.
        path: PathBuf,
        /// What is missing or wrong.
        reason: String,
    },

    /// The dataset was written in a format version this build does not read.
    #[error("{path} has dataset format version {found}; this build reads version {supported}")]
    UnsupportedVersion {
        /// Manifest or shard.
        path: PathBuf,
        /// Version found.
        found: String,
        /// Version this build reads and writes.
        supported: u32,
    },

    /// A file is damaged or inconsistent with the manifest.
    #[error("corrupt dataset file {path}: {reason}")]
    Corrupt {
        /// Manifest or shard.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },

    /// The episode id is already committed with different content.
    #[error(
        "episode {episode_id} is already in the dataset with content hash {existing}; \
         the new commit has content hash {new}"
    )]
    Conflict {
        /// Episode.
        episode_id: String,
        /// Hash of the committed episode.
        existing: String,
        /// Hash of the refused commit.
        new: String,
    },

    /// The episode cannot be stored as given (inconsistent ids or indexes, NaN, a raw frame of
    /// the wrong size, …). Retrying the same episode fails the same way.
    #[error("episode {episode_id} cannot be stored: {reason}")]
    InvalidEpisode {
        /// Episode.
        episode_id: String,
        /// What is wrong with it.
        reason: String,
    },

    /// No episode with this id in the dataset.
    #[error("episode {episode_id} is not in {path}")]
    EpisodeNotFound {
        /// Episode asked for.
        episode_id: String,
        /// Dataset directory or shard.
        path: PathBuf,
    },

    /// An episode read back does not hash to the `content_hash` stored with it.
    #[error(
        "episode {episode_id} in {path} does not match its content hash \
         (stored {stored}, rebuilt {rebuilt})"
    )]
    HashMismatch {
        /// Episode.
        episode_id: String,
        /// Shard.
        path: PathBuf,
        /// Hash stored in the episode's metadata record.
        stored: String,
        /// Hash of what was rebuilt from the shard.
        rebuilt: String,
    },

    /// An audit report could not be rendered (a plot failed to draw).
    #[error("cannot render the audit report: {reason}")]
    Report {
        /// What failed.
        reason: String,
    },

    /// A command that writes a new dataset was given an output directory that already holds
    /// files; it refuses rather than mix datasets.
    #[error("the output directory {path} exists and is not empty; choose a new directory")]
    OutputNotEmpty {
        /// Output directory.
        path: PathBuf,
    },

    /// An augmentation (`corral dataset augment`) was given a bad specification, or cannot be
    /// applied to an episode (a camera frame that does not decode, …).
    #[error("augmentation {spec:?}: {reason}")]
    Augmentation {
        /// The transform specification, e.g. `obs-noise:0.01`.
        spec: String,
        /// What is wrong, naming the episode, step and camera where one is involved.
        reason: String,
    },
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn mcap(path: impl Into<PathBuf>, source: mcap::McapError) -> Self {
        DatasetError::Mcap {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn corrupt(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        DatasetError::Corrupt {
            path: path.into(),
            reason: reason.into(),
        }
    }

    pub(crate) fn invalid(episode_id: &str, reason: impl Into<String>) -> Self {
        DatasetError::InvalidEpisode {
            episode_id: episode_id.to_owned(),
            reason: reason.into(),
        }
    }
}
