//! Coordinator → worker: opening and closing sessions.

use serde::{Deserialize, Serialize};

use crate::record::ActionSpace;
use crate::teleop_to_coordinator::Assignment;

/// Query on `corral/v1/worker/{worker_id}/control`: host this session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OpenSession {
    /// The assignment the operator will receive.
    pub assignment: Assignment,
    /// Proficiency label of the operator, copied into every episode's tags.
    pub proficiency: String,
    /// Base seed; episode `k` of the session uses `seed_base + k`.
    pub seed_base: u64,
}

/// Reply to [`OpenSession`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum OpenSessionReply {
    /// The worker hosts the session now.
    Opened {
        /// Language instruction template of the task, as the simulator declares it.
        instruction: String,
        /// Action space of the embodiment, which the operator's client needs.
        action_space: ActionSpace,
    },
    /// The worker cannot (full, unknown embodiment, shutting down).
    Refused {
        /// Why.
        reason: String,
    },
}

/// Query on `corral/v1/worker/{worker_id}/control`: stop hosting this session.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CloseSession {
    /// Session.
    pub session_id: String,
    /// Why, forwarded to the operator.
    pub reason: String,
}
