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
    /// Time limits the worker enforces on its own (so they hold even if the coordinator is
    /// gone).
    pub limits: SessionLimits,
    /// Simulator options of the plan line as JSON (randomisation, cameras); empty = the
    /// simulator's defaults.
    pub env_options: String,
    /// The coordinator's signed grant: the worker opens the session only if it verifies under
    /// the pinned coordinator key, names this worker, has not expired, and every field above
    /// equals it.
    pub grant: crate::auth::SignedGrant,
    /// The session's event key (see [`crate::auth`]); its hash is in the grant.
    pub event_key: [u8; 32],
    /// Every key of this worker the coordinator trusts or trusted, signed by the grant's
    /// signer: the worker hands it on with each episode, so the dataset can show its key was
    /// listed.
    pub worker_keys: crate::provenance::Signed<crate::provenance::WorkerKeyList>,
    /// The coordinator's key rotations, oldest first, each signed by the key it retired: how a
    /// worker that pinned an older coordinator key comes to trust the grant's signer.
    pub coordinator_rotations: Vec<crate::provenance::Signed<crate::provenance::KeyRotation>>,
}

/// The time limits of one session, on the wall clock (ns since the Unix epoch).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SessionLimits {
    /// No episode may start after this; the session ends here (operator fatigue limit).
    pub ends_at_ns: u64,
    /// An episode running at `ends_at_ns` may finish within this many seconds; after that it
    /// is aborted and the worker stops accepting the session's actions.
    pub grace_s: f64,
    /// When to warn the operator that the session is about to end.
    pub warn_at_ns: u64,
}

impl SessionLimits {
    /// No limit (a session that never times out).
    pub const NONE: SessionLimits = SessionLimits {
        ends_at_ns: u64::MAX,
        grace_s: 0.0,
        warn_at_ns: u64::MAX,
    };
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
    /// Let the running episode finish (and be recorded) first: the session ends at its next
    /// episode boundary instead of now (a revoked operator, for example).
    pub after_episode: bool,
}
