//! Records that end up in the dataset: one [`Step`] per control tick and one [`EpisodeMeta`] per
//! episode, plus the robot-state types they share with observations.
//!
//! Units are SI throughout: metres, radians, seconds, newtons, newton-metres. Times on the wall
//! clock are nanoseconds since the Unix epoch (`*_ns`); simulation time is seconds since the
//! episode started (`sim_time_s`).

use serde::{Deserialize, Serialize};

use crate::teleop_to_worker::ActionPayload;

/// A rigid-body pose in the robot's base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, metres, `[x, y, z]`.
    pub position: [f64; 3],
    /// Orientation as a unit quaternion `[x, y, z, w]`.
    pub orientation: [f64; 4],
}

impl Pose {
    /// The identity pose at the origin.
    pub const IDENTITY: Pose = Pose {
        position: [0.0; 3],
        orientation: [0.0, 0.0, 0.0, 1.0],
    };
}

/// Proprioception: what the robot knows about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    /// Joint positions in the embodiment's declared joint order: radians (revolute) or metres
    /// (prismatic).
    pub joint_positions: Vec<f64>,
    /// Joint velocities, same order: rad/s or m/s.
    pub joint_velocities: Vec<f64>,
    /// End-effector pose in the base frame, where the embodiment has an end effector.
    pub ee_pose: Option<Pose>,
}

/// Gripper state, for embodiments with a gripper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GripperState {
    /// Opening between the fingers, metres.
    pub width_m: f64,
    /// Grip force from finger contacts, newtons.
    pub force_n: f64,
}

/// How a camera frame's bytes are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ImageEncoding {
    /// PNG, 8-bit RGB.
    PngRgb8,
    /// PNG, 16-bit grayscale depth in millimetres.
    PngDepthMm16,
    /// Uncompressed row-major RGB, 8 bits per channel.
    RawRgb8,
}

/// One camera frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraImage {
    /// Camera name as the embodiment declares it, e.g. `front` or `wrist`.
    pub camera: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Encoding of [`CameraImage::data`].
    pub encoding: ImageEncoding,
    /// Encoded bytes.
    pub data: Vec<u8>,
}

/// The clocks of one step. Comparing them gives latency and achieved control rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepTimes {
    /// Simulation time after this step, seconds since the episode started.
    pub sim_time_s: f64,
    /// Worker wall clock when the step was taken, ns since the Unix epoch.
    pub worker_wall_ns: u64,
    /// Operator wall clock when the applied action was sent (`None` before the first action).
    pub operator_sent_ns: Option<u64>,
    /// Worker wall clock when the applied action was received (`None` before the first action).
    pub worker_received_ns: Option<u64>,
}

/// Everything recorded at one control tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Episode this step belongs to.
    pub episode_id: String,
    /// Task of that episode.
    pub task_id: String,
    /// Index of the step within the episode, from 0.
    pub index: u32,
    /// Clocks.
    pub times: StepTimes,
    /// Robot state observed at this tick, before the action was applied.
    pub state: RobotState,
    /// Gripper state, for embodiments with a gripper.
    pub gripper: Option<GripperState>,
    /// The action the operator commanded (the latest one received), `None` before any arrived;
    /// the worker then holds the embodiment's neutral action.
    pub action_commanded: Option<ActionPayload>,
    /// Sequence number of the commanded action.
    pub action_seq: Option<u64>,
    /// What the actuators actually received after clipping and inverse kinematics, one value per
    /// actuator in the embodiment's declared order (N·m, N, rad or m per actuator kind).
    pub action_executed: Vec<f64>,
    /// Reward of the transition, as the task defines it.
    pub reward: f64,
    /// Whether the task's success condition held after this step.
    pub success: bool,
    /// Camera frames taken at this tick, by camera name; may be empty.
    pub images: Vec<CameraImage>,
    /// Poses of the task's objects (cube, target, goal, distractors …) at this tick, before the
    /// action was applied; empty for tasks without objects.
    pub objects: Vec<ObjectState>,
}

/// The pose of one named object of the scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectState {
    /// Object name as the task declares it, e.g. `cube`, `goal`, `distractor-0`.
    pub name: String,
    /// Pose in the robot's base frame.
    pub pose: Pose,
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EpisodeOutcome {
    /// The task's success condition was met.
    Success,
    /// The task terminated without success (e.g. the pole fell).
    Failure,
    /// The step limit was reached without success.
    Truncated,
    /// Cut off: session limit, worker shutdown, operator discard. Never counted towards the plan.
    Aborted,
}

/// Describes an embodiment's action space.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionSpace {
    /// Which [`ActionPayload`] variant the embodiment accepts.
    pub kind: ActionKind,
    /// Lower bound per dimension (for `Discrete`: empty).
    pub low: Vec<f64>,
    /// Upper bound per dimension (for `Discrete`: empty).
    pub high: Vec<f64>,
    /// Name of each dimension, e.g. joint names.
    pub names: Vec<String>,
}

/// The kinds of action payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ActionKind {
    /// [`ActionPayload::JointEfforts`].
    JointEfforts,
    /// [`ActionPayload::JointPositions`].
    JointPositions,
    /// [`ActionPayload::EndEffectorDelta`].
    EndEffectorDelta,
    /// [`ActionPayload::Gripper`].
    Gripper,
    /// [`ActionPayload::Discrete`] with this many choices.
    Discrete {
        /// Number of choices; valid values are `0..n`.
        n: u32,
    },
}

/// What [`ActionSpace::clip`] does with a value it cannot move to a bound: NaN, ±∞, or a
/// discrete choice outside `0..n`. Each caller picks one, and says why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unclippable {
    /// Leave it as it is and report [`ClipOutcome::Invalid`]. The worker's choice: an action
    /// from the network with a NaN or a choice `>= n` is rejected (by validation), never
    /// silently mapped to something it did not say.
    Keep,
    /// Replace it by the space's neutral value: a continuous value by the bound nearest 0
    /// (`0` clamped into `[low, high]`: no motion for deltas and efforts, open for a gripper),
    /// a discrete choice by the last one, `n - 1`; and drop an end-effector gripper value the
    /// space has no dimension for. The choice of whoever must always produce a sendable action
    /// from their own numbers: teleop input, scripted operators, a policy's decoded output.
    Neutral,
}

/// What [`ActionSpace::clip`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClipOutcome {
    /// Every value was already valid; the action is returned unchanged.
    Within,
    /// Some value was moved: a finite value to its bound or, with [`Unclippable::Neutral`], an
    /// unclippable value to the neutral one.
    Clipped,
    /// The action is returned exactly as it came, and it is not valid for the space: with
    /// [`Unclippable::Keep`] it holds an unclippable value, or (with either choice) it is of
    /// another kind or size than the space, or the space's bounds are malformed (unequal
    /// lengths, NaN, `low > high`). Validation says which.
    Invalid,
}

/// An action after [`ActionSpace::clip`].
#[derive(Debug, Clone, PartialEq)]
pub struct Clipped {
    /// The action, clipped.
    pub action: ActionPayload,
    /// What the clip did.
    pub outcome: ClipOutcome,
}

impl Clipped {
    /// Whether any value moved.
    pub fn clipped(&self) -> bool {
        self.outcome == ClipOutcome::Clipped
    }
}

impl ActionSpace {
    /// The one action-clipping rule of corral: `action` with every finite continuous value
    /// outside its dimension's `[low, high]` moved to the nearer bound, and with values that
    /// have no nearer bound (NaN, ±∞, a discrete choice `>= n`) treated as `unclippable` says.
    ///
    /// The worker clips with [`Unclippable::Keep`] and then validates what it would apply, so a
    /// finite out-of-bounds value is applied at its bound and a NaN is rejected; teleop clients,
    /// scripted operators and policies clip with [`Unclippable::Neutral`]; augmentation, whose
    /// values are finite, with [`Unclippable::Keep`]. An action the rule cannot make valid (see
    /// [`ClipOutcome::Invalid`]) comes back exactly as it came. Never panics.
    ///
    /// ```
    /// use corral_wire::record::{ActionKind, ActionSpace, ClipOutcome, Unclippable};
    /// use corral_wire::teleop_to_worker::ActionPayload;
    ///
    /// let space = ActionSpace {
    ///     kind: ActionKind::JointEfforts,
    ///     low: vec![-2.0, 0.0],
    ///     high: vec![2.0, 1.0],
    ///     names: vec!["hinge".into(), "slide".into()],
    /// };
    /// let c = space.clip(&ActionPayload::JointEfforts(vec![3.5, 0.5]), Unclippable::Keep);
    /// assert_eq!(c.action, ActionPayload::JointEfforts(vec![2.0, 0.5]));
    /// assert_eq!(c.outcome, ClipOutcome::Clipped);
    /// let nan = ActionPayload::JointEfforts(vec![f64::NAN, 0.5]);
    /// assert_eq!(space.clip(&nan, Unclippable::Keep).outcome, ClipOutcome::Invalid);
    /// let c = space.clip(&nan, Unclippable::Neutral);
    /// assert_eq!(c.action, ActionPayload::JointEfforts(vec![0.0, 0.5]));
    /// ```
    pub fn clip(&self, action: &ActionPayload, unclippable: Unclippable) -> Clipped {
        let neutral = unclippable == Unclippable::Neutral;
        let unchanged = |outcome| Clipped {
            action: action.clone(),
            outcome,
        };
        if let ActionKind::Discrete { n } = self.kind {
            let ActionPayload::Discrete(v) = *action else {
                return unchanged(ClipOutcome::Invalid);
            };
            return match (v < n, neutral && n > 0) {
                (true, _) => unchanged(ClipOutcome::Within),
                (false, true) => Clipped {
                    action: ActionPayload::Discrete(n - 1),
                    outcome: ClipOutcome::Clipped,
                },
                (false, false) => unchanged(ClipOutcome::Invalid),
            };
        }
        let dims = self.low.len();
        let mut action = action.clone();
        let mut dropped_gripper = false;
        if let ActionPayload::EndEffectorDelta { gripper, .. } = &mut action
            && neutral
            && dims == 6
            && gripper.is_some()
        {
            *gripper = None;
            dropped_gripper = true;
        }
        let mut values = action.values();
        if action.kind() != self.kind || values.len() != dims || self.high.len() != dims {
            return unchanged(ClipOutcome::Invalid);
        }
        let (mut moved, mut invalid) = (dropped_gripper, false);
        for (v, (&low, &high)) in values.iter_mut().zip(self.low.iter().zip(&self.high)) {
            if low.is_nan() || high.is_nan() || low > high {
                // `f64::clamp` panics on such bounds; validation reports them.
                invalid = true;
                continue;
            }
            let new = if v.is_finite() {
                v.clamp(low, high)
            } else if neutral {
                0.0_f64.clamp(low, high)
            } else {
                invalid = true;
                *v
            };
            moved |= new.to_bits() != v.to_bits();
            *v = new;
        }
        if invalid {
            return unchanged(ClipOutcome::Invalid);
        }
        let outcome = if moved {
            ClipOutcome::Clipped
        } else {
            ClipOutcome::Within
        };
        Clipped {
            action: ActionPayload::from_values(self.kind, &values),
            outcome,
        }
    }
}

/// Everything known about one episode: the tags the dataset is filtered and audited by.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Globally unique episode id, `{session_id}-e{index:03}`.
    pub episode_id: String,
    /// Task id, e.g. `pendulum-swingup`.
    pub task_id: String,
    /// Operator id, taken from the coordinator's session (never from what a client claims).
    pub operator_id: String,
    /// Operator proficiency label from the registry, e.g. `better`; empty if unknown.
    pub proficiency: String,
    /// Robot / embodiment name, e.g. `pendulum`.
    pub embodiment: String,
    /// Language instruction shown to the operator.
    pub instruction: String,
    /// Nominal control rate, Hz.
    pub control_rate_hz: f64,
    /// Seed of the episode's randomisation.
    pub seed: u64,
    /// Whether the task's success condition was met.
    pub success: bool,
    /// How the episode ended.
    pub outcome: EpisodeOutcome,
    /// Number of steps.
    pub length: u32,
    /// Worker wall clock at the first step, ns since the Unix epoch.
    pub started_at_ns: u64,
    /// Worker wall clock after the last step, ns since the Unix epoch.
    pub ended_at_ns: u64,
    /// Session the episode was collected in.
    pub session_id: String,
    /// Worker that simulated it.
    pub worker_id: String,
    /// corral version of the worker.
    pub software_version: String,
    /// Joint names in the order of [`RobotState::joint_positions`].
    pub joint_names: Vec<String>,
    /// The embodiment's native action space.
    pub action_space: ActionSpace,
    /// The simulator configuration the episode ran with (task, embodiment, randomisation,
    /// cameras) as JSON, so that it can be re-simulated from its seed and recorded actions;
    /// empty if unknown.
    pub env_config: String,
    /// The worker stepped once per received action instead of on its clock, so wall-clock
    /// rates say nothing about the episode.
    pub lockstep: bool,
}
