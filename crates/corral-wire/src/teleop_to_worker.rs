//! Operator → worker: actions (latest wins) and session control (reliable).

use serde::{Deserialize, Serialize};

/// One action command. Published on `corral/v1/session/{operator_id}/{session_id}/action` with congestion
/// control Drop and express delivery: a late action is worth less than the next one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// Session the action is for (must match the key it was published on).
    pub session_id: String,
    /// Episode the operator believes is running; actions for another episode are discarded.
    pub episode_id: String,
    /// Operator id as the client claims it. Informational: the dataset takes the operator from
    /// the coordinator's session.
    pub operator_id: String,
    /// Strictly increasing per session, at most [`crate::auth::MAX_SEQ_JUMP`] above the last
    /// applied (0 before the first); the worker drops stale, reordered or far-ahead actions.
    pub seq: u64,
    /// Operator wall clock at send, ns since the Unix epoch.
    pub sent_at_ns: u64,
    /// The command itself.
    pub payload: ActionPayload,
    /// BLAKE3 keyed with the session's capability over the framed message up to this field
    /// ([`crate::auth::seal`]). The worker drops an action whose MAC does not verify.
    pub mac: [u8; 32],
}

/// The command, in one of the action spaces an embodiment may declare.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ActionPayload {
    /// Joint position targets, radians or metres, in the embodiment's joint order. Variant 0.
    JointPositions(Vec<f64>),
    /// End-effector delta in the base frame for this control tick. Variant 1.
    EndEffectorDelta {
        /// Translation, metres.
        translation: [f64; 3],
        /// Rotation as an axis-angle vector, radians.
        rotation: [f64; 3],
        /// Gripper command in `[0, 1]` (0 = open, 1 = closed), if the embodiment has one.
        gripper: Option<f64>,
    },
    /// Gripper command alone, `[0, 1]` (0 = open, 1 = closed). Variant 2.
    Gripper(f64),
    /// One of `n` discrete choices (e.g. cart-pole push left = 0 / right = 1). Variant 3.
    Discrete(u32),
    /// Joint efforts: torques (N·m) or forces (N), in the embodiment's actuator order. Variant 4.
    JointEfforts(Vec<f64>),
}

impl ActionPayload {
    /// Every continuous value in the payload, for NaN/Inf checks.
    pub fn values(&self) -> Vec<f64> {
        match self {
            ActionPayload::JointPositions(v) | ActionPayload::JointEfforts(v) => v.clone(),
            ActionPayload::EndEffectorDelta {
                translation,
                rotation,
                gripper,
            } => translation
                .iter()
                .chain(rotation.iter())
                .chain(gripper.iter())
                .copied()
                .collect(),
            ActionPayload::Gripper(g) => vec![*g],
            ActionPayload::Discrete(_) => Vec::new(),
        }
    }

    /// The payload of `kind` holding `values` in [`ActionPayload::values`] order: the inverse of
    /// `values` for a continuous kind. A missing value reads as 0; an end-effector delta has a
    /// gripper exactly when there is a seventh value; for a discrete kind (which has no values)
    /// the result is `Discrete(0)`.
    pub fn from_values(kind: crate::record::ActionKind, values: &[f64]) -> ActionPayload {
        use crate::record::ActionKind;
        let at = |i: usize| values.get(i).copied().unwrap_or(0.0);
        match kind {
            ActionKind::JointPositions => ActionPayload::JointPositions(values.to_vec()),
            ActionKind::JointEfforts => ActionPayload::JointEfforts(values.to_vec()),
            ActionKind::EndEffectorDelta => ActionPayload::EndEffectorDelta {
                translation: [at(0), at(1), at(2)],
                rotation: [at(3), at(4), at(5)],
                gripper: values.get(6).copied(),
            },
            ActionKind::Gripper => ActionPayload::Gripper(at(0)),
            ActionKind::Discrete { .. } => ActionPayload::Discrete(0),
        }
    }

    /// The [`crate::record::ActionKind`] of this payload (`Discrete` reports `n = 0`: the payload
    /// does not know how many choices there are).
    pub fn kind(&self) -> crate::record::ActionKind {
        use crate::record::ActionKind;
        match self {
            ActionPayload::JointPositions(_) => ActionKind::JointPositions,
            ActionPayload::EndEffectorDelta { .. } => ActionKind::EndEffectorDelta,
            ActionPayload::Gripper(_) => ActionKind::Gripper,
            ActionPayload::Discrete(_) => ActionKind::Discrete { n: 0 },
            ActionPayload::JointEfforts(_) => ActionKind::JointEfforts,
        }
    }
}

/// Operator's control of its session, published reliably on
/// `corral/v1/session/{operator_id}/{session_id}/control`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionControl {
    /// Session being controlled.
    pub session_id: String,
    /// Operator as the client claims it. Informational: the MAC, not this field, proves who
    /// sent it.
    pub operator_id: String,
    /// What to do.
    pub command: ControlCommand,
    /// Strictly increasing per session (its own counter, separate from actions'), at most
    /// [`crate::auth::MAX_SEQ_JUMP`] above the last accepted: a replayed control is refused.
    pub seq: u64,
    /// BLAKE3 keyed with the session's capability over the framed message up to this field.
    pub mac: [u8; 32],
}

/// Commands an operator can give its session.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum ControlCommand {
    /// Start the next episode; the worker answers with `EpisodeStarted`.
    StartEpisode,
    /// Abort the running episode and throw the take away (re-record).
    Discard,
    /// The operator is done: end the session after the running episode.
    EndSession,
    /// End the running episode now and record it ("next"): the outcome is `Success` if the
    /// task's success condition holds at the last step taken, otherwise `Failure`. Refused when
    /// no episode is running or it has no step yet.
    EndEpisode,
}
