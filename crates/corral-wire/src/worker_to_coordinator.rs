//! Worker → coordinator: presence and episode accounting.

use serde::{Deserialize, Serialize};

use crate::record::EpisodeMeta;

/// Query on `corral/v1/coordinator/worker`: a worker announces itself and its capacity.
/// Presence afterwards is the liveliness token `corral/v1/alive/worker/{worker_id}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct WorkerHello {
    /// Worker id, unique in the fleet.
    pub worker_id: String,
    /// How many sessions it hosts at once.
    pub capacity: u32,
    /// Embodiments it can simulate.
    pub embodiments: Vec<String>,
    /// Sessions it is hosting right now (non-empty after a coordinator restart).
    pub active_sessions: Vec<String>,
    /// Worker software version.
    pub software_version: String,
    /// The worker's Ed25519 public key, which signs its episode statements.
    pub worker_key: crate::auth::Key32,
    /// When the key is new: its predecessor's signed hand-over (`corral keys rotate worker`).
    /// The coordinator takes a new key for a known worker only with one from the key it trusts.
    pub key_rotation: Option<crate::provenance::Signed<crate::provenance::KeyRotation>>,
}

/// Query on `corral/v1/coordinator/episode`: an episode ended and (if `committed`) is safely in
/// the dataset. Only committed, non-aborted episodes count towards the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReport {
    /// The episode's tags.
    pub meta: EpisodeMeta,
    /// Whether the archiver confirmed the commit.
    pub committed: bool,
    /// The archiver's signed receipt. The coordinator counts an episode only on a receipt
    /// that verifies under the archiver key it trusts, with the receipt's tags.
    pub receipt: Option<crate::auth::SignedReceipt>,
}

/// Query on `corral/v1/coordinator/archiver`: the archiver announces the key that signs its
/// commit receipts. The coordinator trusts it if it equals the pinned key, or on first use.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ArchiverHello {
    /// The archiver's Ed25519 public key.
    pub archiver_key: [u8; 32],
    /// Archiver software version.
    pub software_version: String,
}
