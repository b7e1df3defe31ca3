//! Exports a corral dataset to the formats training code reads: LeRobot v3.0
//! ([`export_lerobot`]: parquet files and JSON metadata, loadable with `lerobot`'s
//! `LeRobotDataset(repo_id, root=PATH)`) and robomimic ([`export_robomimic`]: one HDF5 file per
//! embodiment and task, with `mask/<filter_key>` demo lists per operator and proficiency).
//!
//! Both read the dataset with [`corral_dataset::DatasetReader`] and flatten every episode the
//! same way ([`Layout`]): the observation state is the joint positions, joint velocities,
//! end-effector pose and gripper width and force; the scene is the object poses; the action is
//! the operator's command in the embodiment's native action space, or the standardized
//! cross-embodiment view, or what the actuators executed ([`ActionView`]). Operator,
//! proficiency and the other episode tags travel along (episode metadata columns in LeRobot,
//! demo attributes and filter keys in robomimic). `docs/export.md` describes both layouts.
//!
//! ```no_run
//! use corral_export::{LeRobotOptions, RobomimicOptions, export_lerobot, export_robomimic};
//! use std::path::Path;
//!
//! let summary = export_lerobot(Path::new("dataset"), Path::new("out-lerobot"),
//!                              &LeRobotOptions::default())?;
//! println!("{} episodes, {} frames", summary.episodes, summary.frames);
//! export_robomimic(Path::new("dataset"), Path::new("out-robomimic"),
//!                  &RobomimicOptions::default())?;
//! # Ok::<(), corral_export::ExportError>(())
//! ```

mod error;
pub mod frames;
pub mod lerobot;
pub mod robomimic;
pub mod stats;

use std::path::PathBuf;

pub use error::ExportError;
pub use frames::{ActionView, Layout, SourceOptions};
pub use lerobot::{LeRobotOptions, export_lerobot};
pub use robomimic::{RobomimicOptions, export_robomimic};

/// What an export wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ExportSummary {
    /// The LeRobot dataset directory, or the robomimic files.
    pub files: Vec<PathBuf>,
    /// Episodes exported.
    pub episodes: u64,
    /// Frames exported.
    pub frames: u64,
}
