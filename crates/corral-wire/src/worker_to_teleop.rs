//! Worker → operator: observations (latest wins) and session events (reliable).

use serde::{Deserialize, Serialize};

use crate::record::{CameraImage, EpisodeOutcome, GripperState, ObjectState, RobotState};

/// What the operator sees after each control tick, on `corral/v1/session/{operator_id}/{session_id}/obs`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Session.
    pub session_id: String,
    /// Running episode.
    pub episode_id: String,
    /// Index of the step just taken, from 0.
    pub step: u32,
    /// Sequence number of the last action applied (`None` before the first).
    pub last_action_seq: Option<u64>,
    /// Episode clock: simulation seconds since the episode started.
    pub episode_time_s: f64,
    /// Worker wall clock when the observation was taken, ns since the Unix epoch.
    pub worker_wall_ns: u64,
    /// Robot state after the step.
    pub state: RobotState,
    /// Gripper state, if any.
    pub gripper: Option<GripperState>,
    /// One compressed camera frame, if the embodiment has a camera.
    pub image: Option<CameraImage>,
    /// Reward of the step.
    pub reward: f64,
    /// Whether the success condition holds now.
    pub success: bool,
    /// Whether this was the episode's last step.
    pub done: bool,
    /// Poses of the task's objects after the step. Privileged simulator state: scripted
    /// operators read it the way people read the camera image.
    pub objects: Vec<ObjectState>,
}

/// Something happened in a session; on `corral/v1/session/{operator_id}/{session_id}/event`, reliable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionEvent {
    /// Session.
    pub session_id: String,
    /// Worker wall clock, ns since the Unix epoch.
    pub at_ns: u64,
    /// What happened.
    pub kind: SessionEventKind,
    /// BLAKE3 keyed with the session's event key (held by the worker and the coordinator
    /// only) over the framed message up to this field. Operators may ignore it.
    pub mac: [u8; 32],
}

/// Kinds of session event.
// `Reassigned` carries a whole assignment (with its capability) and is far larger than the
// other kinds. It is sent once per lost session, so the size costs nothing; boxing it would
// change the public type for every user without changing a byte on the wire.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SessionEventKind {
    /// An episode began; actions must now carry this episode id.
    EpisodeStarted {
        /// New episode.
        episode_id: String,
        /// Its language instruction.
        instruction: String,
        /// Its randomisation seed.
        seed: u64,
        /// Index of the episode within the session, from 0.
        index: u32,
    },
    /// An episode ended.
    EpisodeEnded {
        /// Episode.
        episode_id: String,
        /// How it ended.
        outcome: EpisodeOutcome,
        /// Number of steps recorded.
        steps: u32,
    },
    /// A warning for the operator, e.g. the session limit is near.
    Warning {
        /// Shown as-is.
        message: String,
    },
    /// The session is over; no further actions are accepted.
    SessionClosed {
        /// Why.
        reason: String,
        /// Episodes recorded in the session (some may still be on their way to the archiver;
        /// the coordinator keeps them reserved until they are reported).
        episodes_recorded: u32,
    },
    /// The session's worker died; the coordinator opened a new session for the operator
    /// elsewhere. Published by the coordinator on the old session's event key. The
    /// assignment's `capability` is sealed with the old session's capability
    /// ([`crate::auth::seal_capability`]): only the operator can open it.
    Reassigned {
        /// The new session.
        assignment: crate::teleop_to_coordinator::Assignment,
    },
    /// The session's time limits, sent when the session opens.
    Limits {
        /// Wall clock at which the session ends, ns since the Unix epoch.
        ends_at_ns: u64,
        /// Seconds an episode running at the end may still take.
        grace_s: f64,
    },
}
