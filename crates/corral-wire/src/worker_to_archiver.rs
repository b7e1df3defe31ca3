//! Worker → archiver: whole episodes, acknowledged.

use serde::{Deserialize, Serialize};

use crate::record::{EpisodeMeta, Step};

/// Query on `corral/v1/archiver/commit`: one finished episode. The worker keeps it until a
/// [`CommitReply`] says it is durable; re-sending is safe (commits are idempotent by episode id
/// and content hash).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Tags.
    pub meta: EpisodeMeta,
    /// Every step, in order.
    pub steps: Vec<Step>,
}

/// Reply to [`EpisodeRecord`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum CommitReply {
    /// Durable in the dataset.
    Committed {
        /// Episode.
        episode_id: String,
        /// The archiver's signed receipt; the worker deletes its copy only if it verifies.
        receipt: crate::auth::SignedReceipt,
    },
    /// Already committed earlier with identical content; nothing written.
    AlreadyCommitted {
        /// Episode.
        episode_id: String,
        /// The archiver's signed receipt.
        receipt: crate::auth::SignedReceipt,
    },
    /// Not written; the worker should keep the episode and retry later.
    Failed {
        /// Episode.
        episode_id: String,
        /// Why.
        reason: String,
    },
}
