//! The corral dataset: episodes stored as MCAP shards in a directory, written by the archiver and
//! read by `corral dataset info`, training pipelines and Foxglove.
//!
//! A dataset is a directory holding `manifest.json` and shard files `episodes-00000.mcap`,
//! `episodes-00001.mcap`, … Each shard holds whole episodes: per step a JSON record on
//! `/corral/step` (with a standardized cross-embodiment action view, [`standard_action`]), one
//! `foxglove.CompressedImage` per camera frame on `/camera/<name>`, a `foxglove.PoseInFrame` on
//! `/robot/ee_pose`, a `corral.JointState` JSON on `/robot/joint_states` and a
//! `foxglove.FrameTransforms` on `/tf`; per episode a metadata record `episode/<episode_id>`
//! with its tags; per embodiment used in a shard a metadata record `embodiment/<name>` and, when
//! its [`EmbodimentDefinition`] is known, its URDF as an attachment. `docs/dataset-format.md` is
//! the full contract for readers outside Rust.
//!
//! [`DatasetWriter::commit`] makes an episode durable before it returns and is idempotent by
//! episode id and [`content_hash`]. [`DatasetReader`] lists episodes from their metadata records
//! and rebuilds any of them exactly, checking the content hash; it also reads a shard whose
//! writer died (no footer), ignoring the torn tail after the last committed episode.
//!
//! Around them: [`validate`], the quality gate the archiver runs before every commit (failing
//! episodes are committed in quarantine, [`Validation`]); [`stats`], exact per-dimension
//! statistics stored with every episode, which add up across episodes and datasets; [`merge`],
//! [`filter`] and [`recover`], the library side of `corral dataset merge | filter | recover`.
//! [`augment`] writes seeded, tagged augmented copies of a dataset's episodes for training.
//!
//! ```
//! use corral_dataset::{CommitOutcome, DatasetReader, DatasetWriter, WriterOptions};
//! use corral_wire::record::*;
//! use corral_wire::teleop_to_worker::ActionPayload;
//! use corral_wire::worker_to_archiver::EpisodeRecord;
//!
//! let step = Step {
//!     episode_id: "s1-e000".into(),
//!     task_id: "pendulum-swingup".into(),
//!     index: 0,
//!     times: StepTimes {
//!         sim_time_s: 0.02,
//!         worker_wall_ns: 1_700_000_000_000_000_000,
//!         operator_sent_ns: None,
//!         worker_received_ns: None,
//!     },
//!     state: RobotState {
//!         joint_positions: vec![0.1],
//!         joint_velocities: vec![0.0],
//!         ee_pose: None,
//!     },
//!     gripper: None,
//!     action_commanded: Some(ActionPayload::JointEfforts(vec![0.5])),
//!     action_seq: Some(1),
//!     action_executed: vec![0.5],
//!     reward: -1.0,
//!     success: false,
//!     images: vec![],
//!     objects: vec![],
//! };
//! let episode = EpisodeRecord {
//!     meta: EpisodeMeta {
//!         episode_id: "s1-e000".into(),
//!         task_id: "pendulum-swingup".into(),
//!         operator_id: "alice".into(),
//!         proficiency: "better".into(),
//!         embodiment: "pendulum".into(),
//!         instruction: "Swing the pendulum up".into(),
//!         control_rate_hz: 50.0,
//!         seed: 7,
//!         success: false,
//!         outcome: EpisodeOutcome::Truncated,
//!         length: 1,
//!         started_at_ns: 1_700_000_000_000_000_000,
//!         ended_at_ns: 1_700_000_000_020_000_000,
//!         session_id: "s1".into(),
//!         worker_id: "w1".into(),
//!         software_version: corral_wire::SOFTWARE_VERSION.into(),
//!         joint_names: vec!["hinge".into()],
//!         action_space: ActionSpace {
//!             kind: ActionKind::JointEfforts,
//!             low: vec![-2.0],
//!             high: vec![2.0],
//!             names: vec!["hinge".into()],
//!         },
//!         env_config: String::new(),
//!         lockstep: false,
//!     },
//!     steps: vec![step],
//! };
//!
//! let dir = tempfile::tempdir()?;
//! let dataset = dir.path().join("demo");
//! let mut writer = DatasetWriter::create_or_open(&dataset, WriterOptions::default())?;
//! assert_eq!(writer.commit(&episode)?, CommitOutcome::Written);
//! assert_eq!(writer.commit(&episode)?, CommitOutcome::AlreadyPresent);
//! writer.finish()?;
//!
//! let reader = DatasetReader::open(&dataset)?;
//! assert_eq!(reader.episodes().len(), 1);
//! assert_eq!(reader.read_episode("s1-e000")?, episode);
//! println!("{}", reader.info()?);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Architecture invariant: this is the only crate that knows the MCAP layout. It depends on
//! neither zenoh nor tokio; its I/O is blocking `std::fs` (run it on a blocking thread from async
//! code).

pub mod audit;
pub mod augment;
mod error;
pub mod filter;
mod hash;
mod info;
pub mod layout;
mod manifest;
pub mod merge;
pub mod provenance;
mod reader;
pub mod recover;
mod shard;
pub mod stats;
mod success;
pub mod validate;
pub mod verdicts;
mod writer;

pub use audit::{AuditOptions, AuditReport, audit_dir, render_html};
pub use augment::{AugmentSummary, Transform, augment_dataset, augment_episode};
pub use error::DatasetError;
pub use hash::{content_fingerprint, content_hash};
pub use info::{CurrentVerdicts, DatasetInfo, ShardInfo};
pub use layout::{EmbodimentDefinition, FORMAT_VERSION, StandardAction, standard_action};
pub use reader::{DatasetReader, EpisodeEntry};
pub use writer::{
    CommitOutcome, CommitTags, DatasetSummary, DatasetWriter, FINGERPRINT_TAG, Validation,
    WriterOptions,
};

#[cfg(test)]
#[path = "../tests/it/fixtures.rs"]
mod fixtures;

#[cfg(test)]
mod tests {
    use crate::fixtures;
    use crate::hash::Canonical;

    /// The hand-written canonical encoding is byte for byte the wire codec's bincode layout.
    #[test]
    fn canonical_encoding_is_the_wire_bincode_layout() {
        for episode in [
            fixtures::full_episode("s9-e000", 5),
            fixtures::minimal_episode("s9-e001"),
        ] {
            let mut ours = Canonical(Vec::new());
            ours.episode(&episode);
            let theirs =
                bincode::serde::encode_to_vec(&episode, bincode::config::legacy()).unwrap();
            assert_eq!(ours.0, theirs);
        }
    }
}
