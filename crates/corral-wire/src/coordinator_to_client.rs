//! Coordinator → any client: the status of collection (`corral status`, the dashboard).

use serde::{Deserialize, Serialize};

/// Reply to `StatusRequest` on `corral/v1/coordinator/status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Coordinator wall clock when the status was taken, ns since the Unix epoch.
    pub at_ns: u64,
    /// Every registered operator.
    pub operators: Vec<OperatorStatus>,
    /// Every line of the plan.
    pub plan: Vec<PlanRowStatus>,
    /// Workers present.
    pub workers: Vec<WorkerStatus>,
    /// Whether every plan line is met.
    pub plan_complete: bool,
}

/// One operator's state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OperatorStatus {
    /// Operator id.
    pub operator_id: String,
    /// Proficiency label.
    pub proficiency: String,
    /// `idle`, `in_session`, `on_break` or `daily_cap`.
    pub state: String,
    /// Open session, if any.
    pub session_id: Option<String>,
    /// Seconds left in the open session.
    pub session_left_s: Option<f64>,
    /// Seconds of mandatory break left.
    pub break_left_s: Option<f64>,
    /// Seconds collected today (all sessions).
    pub today_s: f64,
    /// Committed episodes, all time.
    pub committed: u32,
}

/// Progress of one plan line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanRowStatus {
    /// Task id.
    pub task_id: String,
    /// Embodiment.
    pub embodiment: String,
    /// Successful episodes wanted.
    pub target: u32,
    /// Successful committed episodes so far.
    pub successes: u32,
    /// Committed episodes so far (successful or not).
    pub committed: u32,
    /// Distinct operators with a successful episode.
    pub operators: u32,
    /// Distinct operators required.
    pub min_operators: u32,
    /// Largest share of one operator among the successes, in [0, 1].
    pub top_share: f64,
}

/// One worker's load.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkerStatus {
    /// Worker id.
    pub worker_id: String,
    /// Sessions it hosts at once.
    pub capacity: u32,
    /// Sessions open on it now.
    pub sessions: u32,
}
