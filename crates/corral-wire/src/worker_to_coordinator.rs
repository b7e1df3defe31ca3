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
}

/// Query on `corral/v1/coordinator/episode`: an episode ended and (if `committed`) is safely in
/// the dataset. Only committed, non-aborted episodes count towards the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReport {
    /// The episode's tags.
    pub meta: EpisodeMeta,
    /// Whether the archiver confirmed the commit.
    pub committed: bool,
}
