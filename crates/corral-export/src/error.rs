//! [`ExportError`]: everything an export can fail with.

use std::path::PathBuf;

/// Why an export failed. Every variant names the file, dataset or episode it is about.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Reading the source dataset failed.
    #[error("reading the source dataset: {0}")]
    Dataset(#[from] corral_dataset::DatasetError),
    /// A file-system operation failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// File or directory being accessed.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The output directory exists and is not empty; nothing was written.
    #[error("output {path} already exists and is not empty; choose a new directory or empty it")]
    OutputNotEmpty {
        /// The output directory.
        path: PathBuf,
    },
    /// The dataset holds no episode to export.
    #[error("nothing to export from {path}: {reason}")]
    Empty {
        /// The source dataset.
        path: PathBuf,
        /// Why: no episodes at all, none of the embodiment, all quarantined or empty.
        reason: String,
    },
    /// The dataset mixes embodiments and none was chosen.
    #[error(
        "the dataset mixes embodiments ({}); choose one with --embodiment",
        .embodiments.join(", ")
    )]
    MixedEmbodiments {
        /// Every embodiment the dataset holds, sorted.
        embodiments: Vec<String>,
    },
    /// The chosen embodiment is not in the dataset.
    #[error("embodiment {wanted:?} is not in the dataset (it holds: {})", .available.join(", "))]
    UnknownEmbodiment {
        /// What was asked for.
        wanted: String,
        /// Every embodiment the dataset holds, sorted.
        available: Vec<String>,
    },
    /// An episode does not fit the layout the export took from the first one (different
    /// joints, cameras or action space), or carries data the format cannot hold.
    #[error("episode {episode_id}: {reason}")]
    Episode {
        /// The offending episode.
        episode_id: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An option is out of range.
    #[error("invalid option: {0}")]
    Option(String),
    /// Writing a parquet file failed.
    #[error("writing parquet file {path}: {reason}")]
    Parquet {
        /// The file.
        path: PathBuf,
        /// The parquet or arrow error.
        reason: String,
    },
    /// Writing an HDF5 file failed.
    #[error("writing HDF5 file {path}: {reason}")]
    Hdf5 {
        /// The file.
        path: PathBuf,
        /// The libhdf5 error.
        reason: String,
    },
}

impl ExportError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ExportError::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn episode(episode_id: &str, reason: impl Into<String>) -> Self {
        ExportError::Episode {
            episode_id: episode_id.to_owned(),
            reason: reason.into(),
        }
    }
}
