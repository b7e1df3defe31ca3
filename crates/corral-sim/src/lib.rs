//! Simulated robots and tasks on rapier3d: the environments a corral worker steps, and scripted
//! operators that drive them without a human.
//!
//! Two tasks, both articulated rapier3d multibodies (reduced-coordinate joints) with the
//! constants of their gymnasium namesakes:
//!
//! | task id            | embodiment | joints                     | action                    | rate  | limit |
//! |--------------------|------------|----------------------------|---------------------------|-------|-------|
//! | `pendulum-swingup` | `pendulum` | `hinge` (revolute)         | `JointEfforts`, 1 × ±2 N·m | 20 Hz | 200   |
//! | `cartpole-balance` | `cartpole` | `cart` (prismatic), `pole` (revolute) | `Discrete { n: 2 }` (±10 N) | 50 Hz | 500 |
//!
//! An [`Env`] is reset with a seed (same seed, same episode), stepped with the latest action (or
//! `None` before any arrived, which applies the task's neutral action), and can render a small
//! PNG side view per declared camera. See each task module for its exact reward, success and
//! termination rules.
//!
//! ```
//! use corral_sim::{EnvConfig, make_env, scripted::ScriptedOperator};
//!
//! let mut env = make_env("cartpole-balance").unwrap();
//! let mut bot = ScriptedOperator::expert(&EnvConfig::new("cartpole-balance"), 7).unwrap();
//! let mut observed = env.reset(7);
//! let mut steps = 0;
//! loop {
//!     let action = bot.act(&observed);
//!     let result = env.step(Some(&action)).unwrap();
//!     steps += 1;
//!     observed = result.observed;
//!     if result.terminated || result.truncated {
//!         assert!(result.success, "the expert balances the pole for all 500 steps");
//!         break;
//!     }
//! }
//! assert_eq!(steps, env.spec().max_steps);
//! let frame = env.render("front").unwrap();
//! assert_eq!((frame.width, frame.height), (96, 96));
//! ```
//!
//! Architecture invariant: simulation knows nothing of the network. This crate depends on
//! neither zenoh nor tokio, and does no I/O; it is driven step by step by whoever owns it.

pub mod arm;
mod cartpole;
mod config;
pub mod embodiment;
mod error;
pub mod expert;
mod pendulum;
mod physics;
pub mod raster;
mod registry;
mod render;
pub mod scripted;

use corral_wire::record::{
    ActionKind, ActionSpace, CameraImage, EpisodeOutcome, GripperState, ObjectState, RobotState,
};
use corral_wire::teleop_to_worker::ActionPayload;

pub use config::{CameraOptions, EnvConfig, EnvOptions, MAX_DISTRACTORS, Randomization};
pub use error::SimError;
pub use registry::{embodiments_for, expert_for, tasks};

/// Id of the pendulum swing-up task.
pub const PENDULUM_SWINGUP: &str = corral_wire::tasks::PENDULUM_SWINGUP;
/// Id of the cart-pole balancing task.
pub const CARTPOLE_BALANCE: &str = corral_wire::tasks::CARTPOLE_BALANCE;

/// What an environment declares about itself; constant for its lifetime.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSpec {
    /// Task id, e.g. `pendulum-swingup`.
    pub task_id: String,
    /// Robot / embodiment name, e.g. `pendulum`.
    pub embodiment: String,
    /// Language instruction shown to the operator.
    pub instruction: String,
    /// Joint names, in the order of [`RobotState::joint_positions`].
    pub joint_names: Vec<String>,
    /// The action space [`Env::step`] accepts.
    pub action_space: ActionSpace,
    /// Control rate, Hz: one [`Env::step`] advances simulation time by `1 / control_rate_hz`
    /// seconds.
    pub control_rate_hz: f64,
    /// Truncation limit, steps: the step that reaches it reports `truncated` (unless it
    /// terminated).
    pub max_steps: u32,
    /// Camera names [`Env::render`] accepts, e.g. `["front"]`.
    pub cameras: Vec<String>,
}

/// What the robot senses at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Observed {
    /// Proprioception: joint positions (rad / m), velocities (rad/s, m/s), end-effector pose.
    pub state: RobotState,
    /// Gripper state, for embodiments with a gripper.
    pub gripper: Option<GripperState>,
    /// Poses of the task's objects (empty for tasks without objects).
    pub objects: Vec<ObjectState>,
    /// Simulation time, seconds since the episode started (reset).
    pub sim_time_s: f64,
}

/// The outcome of one [`Env::step`].
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    /// State after the step.
    pub observed: Observed,
    /// What the actuators received, one value per actuator: torque in N·m for the pendulum,
    /// force on the cart in N for the cart-pole.
    pub executed: Vec<f64>,
    /// Reward of the transition, as the task defines it.
    pub reward: f64,
    /// Whether the task's success condition was met with this step.
    pub success: bool,
    /// The episode reached a terminal state (success or failure); no further steps.
    pub terminated: bool,
    /// The step limit was reached without terminating; no further steps.
    pub truncated: bool,
}

impl StepResult {
    /// Whether the episode is over after this step.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }

    /// How the episode ended, if it ended with this step: success wins (the cart-pole's success
    /// is reaching the step limit, so it is also `truncated`), then a termination without
    /// success is a failure, then truncation. `None` while the episode runs.
    pub fn outcome(&self) -> Option<EpisodeOutcome> {
        if self.success {
            Some(EpisodeOutcome::Success)
        } else if self.terminated {
            Some(EpisodeOutcome::Failure)
        } else if self.truncated {
            Some(EpisodeOutcome::Truncated)
        } else {
            None
        }
    }
}

/// A simulated task. Environments from [`make_env`] start reset with seed 0.
pub trait Env: Send {
    /// What the environment declares.
    fn spec(&self) -> &EnvSpec;

    /// Starts a new episode; the initial state is a pure function of `seed`.
    fn reset(&mut self, seed: u64) -> Observed;

    /// The current state, without changing it.
    fn observe(&self) -> Observed;

    /// Advances one control step. `None` = no action received yet: apply the task's neutral
    /// action (zero torque, zero force).
    ///
    /// The action is checked with [`validate_action`] first; an invalid action is an error
    /// and leaves the state untouched. Stepping a finished episode is
    /// [`SimError::EpisodeOver`].
    fn step(&mut self, action: Option<&ActionPayload>) -> Result<StepResult, SimError>;

    /// Renders camera `camera` (one of [`EnvSpec::cameras`]) as a PNG-encoded RGB8 frame.
    fn render(&self, camera: &str) -> Result<CameraImage, SimError>;

    /// Every frame of this tick: each declared camera's RGB frame, in [`EnvSpec::cameras`]
    /// order, each followed by its depth frame (`<camera>/depth`) when depth is configured.
    fn frames(&mut self) -> Result<Vec<CameraImage>, SimError> {
        let cameras = self.spec().cameras.clone();
        cameras.iter().map(|c| self.render(c)).collect()
    }
}

/// A fresh environment for `task_id` on its default robot with default options, reset with
/// seed 0.
pub fn make_env(task_id: &str) -> Result<Box<dyn Env>, SimError> {
    build_env(&EnvConfig::new(task_id))
}

/// A fresh environment as `config` describes it, reset with seed 0.
pub fn build_env(config: &EnvConfig) -> Result<Box<dyn Env>, SimError> {
    config.options.validate()?;
    registry::build(config)
}

pub(crate) fn unknown_task(task_id: &str) -> SimError {
    SimError::UnknownTask {
        task_id: task_id.to_owned(),
        known: tasks(),
    }
}

/// Checks `action` against `space`.
///
/// Rejects NaN/Inf values, a payload of another kind, a wrong number of values, values outside
/// `[low, high]`, and discrete choices outside `0..n`. A malformed space (bounds of unequal
/// length, `low > high`, NaN bounds) is [`SimError::InvalidActionSpace`].
pub fn validate_action(space: &ActionSpace, action: &ActionPayload) -> Result<(), SimError> {
    let got = action.kind();
    let same_kind = match space.kind {
        ActionKind::Discrete { .. } => matches!(got, ActionKind::Discrete { .. }),
        kind => kind == got,
    };
    if !same_kind {
        return Err(SimError::WrongActionKind {
            expected: space.kind,
            got,
        });
    }
    if let (ActionKind::Discrete { n }, ActionPayload::Discrete(value)) = (space.kind, action) {
        if *value >= n {
            return Err(SimError::DiscreteOutOfRange { value: *value, n });
        }
        return Ok(());
    }

    let values = action.values();
    if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(SimError::NonFiniteAction { index, value });
    }
    if space.low.len() != space.high.len() {
        return Err(SimError::InvalidActionSpace {
            reason: format!(
                "{} lower bounds but {} upper bounds",
                space.low.len(),
                space.high.len()
            ),
        });
    }
    if values.len() != space.low.len() {
        return Err(SimError::WrongActionDimension {
            expected: space.low.len(),
            got: values.len(),
        });
    }
    for (index, ((&value, &low), &high)) in
        values.iter().zip(&space.low).zip(&space.high).enumerate()
    {
        if low.is_nan() || high.is_nan() || low > high {
            return Err(SimError::InvalidActionSpace {
                reason: format!("dimension {index}: bounds [{low}, {high}]"),
            });
        }
        // `value` is finite (checked above) and the bounds are numbers.
        if value < low || value > high {
            return Err(SimError::ActionOutOfBounds {
                index,
                value,
                low,
                high,
            });
        }
    }
    Ok(())
}

/// The angle `a` (radians) wrapped to `[-π, π)`.
pub(crate) fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    (a + PI).rem_euclid(TAU) - PI
}

/// `Ok` if `camera` is one of the environment's declared cameras.
pub(crate) fn check_camera(spec: &EnvSpec, camera: &str) -> Result<(), SimError> {
    if spec.cameras.iter().any(|c| c == camera) {
        Ok(())
    } else {
        Err(SimError::UnknownCamera {
            camera: camera.to_owned(),
            available: spec.cameras.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn efforts_space() -> ActionSpace {
        ActionSpace {
            kind: ActionKind::JointEfforts,
            low: vec![-2.0, -1.0],
            high: vec![2.0, 1.0],
            names: vec!["a".into(), "b".into()],
        }
    }

    #[test]
    fn validate_accepts_in_bounds_and_on_the_bounds() {
        let space = efforts_space();
        validate_action(&space, &ActionPayload::JointEfforts(vec![0.5, -0.5])).unwrap();
        validate_action(&space, &ActionPayload::JointEfforts(vec![2.0, -1.0])).unwrap();
    }

    #[test]
    fn validate_rejects_non_finite() {
        let space = efforts_space();
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let err =
                validate_action(&space, &ActionPayload::JointEfforts(vec![0.0, bad])).unwrap_err();
            assert!(
                matches!(err, SimError::NonFiniteAction { index: 1, .. }),
                "{bad}: {err}"
            );
        }
    }

    #[test]
    fn validate_rejects_wrong_kind_and_length() {
        let space = efforts_space();
        let err =
            validate_action(&space, &ActionPayload::JointPositions(vec![0.0, 0.0])).unwrap_err();
        assert!(matches!(err, SimError::WrongActionKind { .. }), "{err}");
        let err = validate_action(&space, &ActionPayload::Discrete(0)).unwrap_err();
        assert!(matches!(err, SimError::WrongActionKind { .. }), "{err}");
        let err = validate_action(&space, &ActionPayload::JointEfforts(vec![0.0])).unwrap_err();
        assert!(
            matches!(
                err,
                SimError::WrongActionDimension {
                    expected: 2,
                    got: 1
                }
            ),
            "{err}"
        );
        let err = validate_action(&space, &ActionPayload::JointEfforts(vec![])).unwrap_err();
        assert!(
            matches!(err, SimError::WrongActionDimension { .. }),
            "{err}"
        );
    }

    #[test]
    fn validate_rejects_out_of_bounds() {
        let space = efforts_space();
        let err =
            validate_action(&space, &ActionPayload::JointEfforts(vec![2.0001, 0.0])).unwrap_err();
        assert!(
            matches!(err, SimError::ActionOutOfBounds { index: 0, .. }),
            "{err}"
        );
        let err =
            validate_action(&space, &ActionPayload::JointEfforts(vec![0.0, -1.5])).unwrap_err();
        assert!(
            matches!(err, SimError::ActionOutOfBounds { index: 1, .. }),
            "{err}"
        );
    }

    #[test]
    fn validate_discrete() {
        let space = ActionSpace {
            kind: ActionKind::Discrete { n: 2 },
            low: vec![],
            high: vec![],
            names: vec!["push".into()],
        };
        validate_action(&space, &ActionPayload::Discrete(0)).unwrap();
        validate_action(&space, &ActionPayload::Discrete(1)).unwrap();
        let err = validate_action(&space, &ActionPayload::Discrete(2)).unwrap_err();
        assert!(
            matches!(err, SimError::DiscreteOutOfRange { value: 2, n: 2 }),
            "{err}"
        );
        let err = validate_action(&space, &ActionPayload::Discrete(u32::MAX)).unwrap_err();
        assert!(matches!(err, SimError::DiscreteOutOfRange { .. }), "{err}");
        let err = validate_action(&space, &ActionPayload::JointEfforts(vec![1.0])).unwrap_err();
        assert!(matches!(err, SimError::WrongActionKind { .. }), "{err}");
    }

    #[test]
    fn validate_rejects_malformed_spaces() {
        let mut space = efforts_space();
        space.high.pop();
        let err =
            validate_action(&space, &ActionPayload::JointEfforts(vec![0.0, 0.0])).unwrap_err();
        assert!(matches!(err, SimError::InvalidActionSpace { .. }), "{err}");
        let mut space = efforts_space();
        space.low[0] = f64::NAN;
        let err =
            validate_action(&space, &ActionPayload::JointEfforts(vec![0.0, 0.0])).unwrap_err();
        assert!(matches!(err, SimError::InvalidActionSpace { .. }), "{err}");
    }

    #[test]
    fn validate_other_continuous_kinds() {
        let space = ActionSpace {
            kind: ActionKind::Gripper,
            low: vec![0.0],
            high: vec![1.0],
            names: vec!["gripper".into()],
        };
        validate_action(&space, &ActionPayload::Gripper(0.3)).unwrap();
        let err = validate_action(&space, &ActionPayload::Gripper(f64::NAN)).unwrap_err();
        assert!(matches!(err, SimError::NonFiniteAction { .. }), "{err}");
        let err = validate_action(&space, &ActionPayload::Gripper(1.5)).unwrap_err();
        assert!(matches!(err, SimError::ActionOutOfBounds { .. }), "{err}");
    }

    /// What the worker does before validating: the one rule, unclippable values kept.
    fn worker_clip(space: &ActionSpace, action: &ActionPayload) -> (ActionPayload, bool) {
        let clipped = space.clip(action, corral_wire::record::Unclippable::Keep);
        let moved = clipped.clipped();
        (clipped.action, moved)
    }

    #[test]
    fn clip_moves_out_of_bounds_values_to_the_bounds() {
        let space = efforts_space();
        let (a, clipped) = worker_clip(&space, &ActionPayload::JointEfforts(vec![2.5, -7.0]));
        assert!(clipped);
        assert_eq!(a, ActionPayload::JointEfforts(vec![2.0, -1.0]));
        validate_action(&space, &a).unwrap();
        // In bounds, and on the bounds: untouched, not reported.
        for inside in [vec![0.5, -0.25], vec![2.0, -1.0]] {
            let payload = ActionPayload::JointEfforts(inside);
            assert_eq!(worker_clip(&space, &payload), (payload.clone(), false));
        }
        // One dimension out: only that one moves.
        let (a, clipped) = worker_clip(&space, &ActionPayload::JointEfforts(vec![0.5, 1.5]));
        assert!(clipped);
        assert_eq!(a, ActionPayload::JointEfforts(vec![0.5, 1.0]));
    }

    #[test]
    fn clip_leaves_what_validation_rejects_to_validation() {
        let space = efforts_space();
        for bad in [
            ActionPayload::JointEfforts(vec![f64::NAN, 5.0]),
            ActionPayload::JointEfforts(vec![f64::INFINITY, 0.0]),
            ActionPayload::JointEfforts(vec![5.0]),
            ActionPayload::JointEfforts(vec![5.0, 5.0, 5.0]),
            ActionPayload::JointPositions(vec![5.0, 5.0]),
            ActionPayload::Discrete(1),
        ] {
            let (a, clipped) = worker_clip(&space, &bad);
            // Compared as text: NaN != NaN.
            assert_eq!(format!("{a:?}"), format!("{bad:?}"));
            assert!(!clipped, "{bad:?}");
            assert!(validate_action(&space, &a).is_err(), "{bad:?}");
        }
        let discrete = ActionSpace {
            kind: ActionKind::Discrete { n: 2 },
            low: vec![],
            high: vec![],
            names: vec!["push".into()],
        };
        let (a, clipped) = worker_clip(&discrete, &ActionPayload::Discrete(7));
        assert_eq!((a, clipped), (ActionPayload::Discrete(7), false));
        // A malformed space is never "fixed" (and `clamp` would panic on low > high).
        let mut malformed = efforts_space();
        malformed.low[0] = 3.0;
        let payload = ActionPayload::JointEfforts(vec![9.0, 0.0]);
        assert_eq!(worker_clip(&malformed, &payload), (payload.clone(), false));
        malformed.low[0] = f64::NAN;
        assert_eq!(worker_clip(&malformed, &payload), (payload, false));
    }

    #[test]
    fn clip_end_effector_delta_and_gripper() {
        let space = ActionSpace {
            kind: ActionKind::EndEffectorDelta,
            low: vec![-0.01, -0.01, -0.01, -0.1, -0.1, -0.1, 0.0],
            high: vec![0.01, 0.01, 0.01, 0.1, 0.1, 0.1, 1.0],
            names: (0..7).map(|i| format!("d{i}")).collect(),
        };
        let (a, clipped) = worker_clip(
            &space,
            &ActionPayload::EndEffectorDelta {
                translation: [0.5, 0.0, -0.005],
                rotation: [0.0, -3.0, 0.05],
                gripper: Some(1.5),
            },
        );
        assert!(clipped);
        assert_eq!(
            a,
            ActionPayload::EndEffectorDelta {
                translation: [0.01, 0.0, -0.005],
                rotation: [0.0, -0.1, 0.05],
                gripper: Some(1.0),
            }
        );
        validate_action(&space, &a).unwrap();
        // Without a gripper value the payload has 6 values: the wrong size for this space.
        let six = ActionPayload::EndEffectorDelta {
            translation: [0.5, 0.0, 0.0],
            rotation: [0.0; 3],
            gripper: None,
        };
        assert_eq!(worker_clip(&space, &six), (six.clone(), false));
        let gripper = ActionSpace {
            kind: ActionKind::Gripper,
            low: vec![0.0],
            high: vec![1.0],
            names: vec!["gripper".into()],
        };
        assert_eq!(
            worker_clip(&gripper, &ActionPayload::Gripper(-0.5)),
            (ActionPayload::Gripper(0.0), true)
        );
    }

    #[test]
    fn unknown_task_is_an_error() {
        let err = make_env("juggling").err().unwrap();
        assert!(
            matches!(&err, SimError::UnknownTask { task_id, .. } if task_id == "juggling"),
            "{err}"
        );
        assert!(make_env("").is_err());
    }

    #[test]
    fn every_listed_task_builds_and_declares_consistently() {
        for &task in tasks() {
            let env = make_env(task).unwrap();
            let spec = env.spec();
            assert_eq!(spec.task_id, task);
            assert!(!spec.instruction.is_empty());
            let obs = env.observe();
            assert_eq!(obs.state.joint_positions.len(), spec.joint_names.len());
            assert_eq!(obs.state.joint_velocities.len(), spec.joint_names.len());
            assert_eq!(obs.sim_time_s, 0.0);
            assert!(obs.state.ee_pose.is_some());
            assert!(spec.cameras.iter().any(|c| c == "front"), "{task}");
            assert!(env.render("no-such-camera").is_err());
        }
    }

    #[test]
    fn env_is_send() {
        fn assert_send<T: Send>() {}
        assert_send::<Box<dyn Env>>();
        assert_send::<scripted::ScriptedOperator>();
    }

    /// Step and frame cost; run on demand with
    /// `cargo test -p corral-sim --release step_and_render_speed -- --ignored --nocapture`.
    #[test]
    #[ignore = "measurement, not a check; run on demand"]
    fn step_and_render_speed() {
        for &task in tasks() {
            let mut env = make_env(task).unwrap();
            let n = 2000u32;
            let mut steps = 0u32;
            let start = std::time::Instant::now();
            while steps < n {
                env.reset(u64::from(steps));
                while steps < n && !env.step(None).unwrap().done() {
                    steps += 1;
                }
            }
            let per_step = start.elapsed() / n;
            let start = std::time::Instant::now();
            let mut bytes = 0;
            for _ in 0..n {
                bytes += env.render("front").unwrap().data.len();
            }
            let per_frame = start.elapsed() / n;
            eprintln!(
                "{task}: {per_step:?} per step, {per_frame:?} per frame ({} bytes)",
                bytes / n as usize
            );
        }
    }

    #[test]
    fn wrap_angle_range() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(0.25) - 0.25).abs() < 1e-12);
        assert!((-PI..PI).contains(&wrap_angle(PI)));
    }

    #[test]
    fn outcome_mapping() {
        let obs = Observed {
            state: RobotState {
                joint_positions: vec![],
                joint_velocities: vec![],
                ee_pose: None,
            },
            gripper: None,
            objects: vec![],
            sim_time_s: 0.0,
        };
        let mut r = StepResult {
            observed: obs,
            executed: vec![],
            reward: 0.0,
            success: false,
            terminated: false,
            truncated: false,
        };
        assert_eq!(r.outcome(), None);
        assert!(!r.done());
        r.truncated = true;
        assert_eq!(r.outcome(), Some(EpisodeOutcome::Truncated));
        r.success = true;
        assert_eq!(r.outcome(), Some(EpisodeOutcome::Success));
        r.success = false;
        r.truncated = false;
        r.terminated = true;
        assert_eq!(r.outcome(), Some(EpisodeOutcome::Failure));
    }
}
