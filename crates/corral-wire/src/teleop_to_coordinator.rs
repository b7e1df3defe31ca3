//! Operator → coordinator: joining, and the assignment that comes back.

use serde::{Deserialize, Serialize};

use crate::record::ActionSpace;

/// Query on `corral/v1/coordinator/join`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Join {
    /// Operator id from the registry.
    pub operator_id: String,
    /// The operator's secret token.
    pub token: String,
    /// What kind of client, e.g. `bot`, `terminal`, `web`, `python`.
    pub client: String,
    /// Client software version.
    pub software_version: String,
}

/// Reply to [`Join`].
// `Assigned` is ~200 bytes larger than the other variants. A reply is built once per session,
// so the size costs nothing. Boxing it would change the public type for every user; that is the
// type owner's call, not a lint's.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum JoinReply {
    /// A session was opened on a worker.
    Assigned(Assignment),
    /// Unknown operator, bad token, or a limit applies.
    Refused {
        /// Shown to the operator.
        reason: String,
    },
    /// Nothing to collect right now (plan complete, or no worker free).
    NoWork {
        /// Shown to the operator.
        reason: String,
        /// Whether retrying later may help (e.g. no worker free yet).
        retry: bool,
    },
}

/// A session: which task, on which worker, under which limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Assignment {
    /// Session id; the session's keys are `corral/v1/session/{operator_id}/{session_id}/…`.
    pub session_id: String,
    /// Operator the session belongs to.
    pub operator_id: String,
    /// Worker hosting it.
    pub worker_id: String,
    /// Task to collect.
    pub task_id: String,
    /// Robot to drive.
    pub embodiment: String,
    /// Language instruction template for the task (each episode's own comes in `EpisodeStarted`).
    pub instruction: String,
    /// Control rate, Hz.
    pub control_rate_hz: f64,
    /// Maximum number of episodes in this session.
    pub max_episodes: u32,
    /// Action space the worker accepts.
    pub action_space: ActionSpace,
    /// Lockstep: the worker steps once per received action instead of on its clock (scripted
    /// operators and benchmarks; people drive in real time).
    pub lockstep: bool,
    /// The session's capability: the key of every `Action` and `SessionControl` MAC. Secret:
    /// it travels only in the operator's `JoinReply`, in `OpenSession`, and sealed in
    /// `Reassigned`.
    pub capability: [u8; 32],
}
