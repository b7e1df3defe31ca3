//! The one error type of `corral-sim`.

use corral_wire::record::ActionKind;

/// Everything that can go wrong in a simulated environment or a scripted operator.
///
/// No function of this crate panics on bad input; it returns one of these instead.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// An [`crate::EnvConfig`] or [`crate::EnvOptions`] value is malformed or out of range.
    #[error("invalid simulator configuration: {reason}")]
    InvalidConfig {
        /// What is wrong, naming the key.
        reason: String,
    },
    /// The task does not run on the requested embodiment.
    #[error("task {task_id:?} does not run on embodiment {embodiment:?}; it runs on {supported:?}")]
    UnsupportedEmbodiment {
        /// The task.
        task_id: String,
        /// The embodiment asked for.
        embodiment: String,
        /// The embodiments the task supports.
        supported: Vec<String>,
    },
    /// [`crate::make_env`] or [`crate::scripted::ScriptedOperator::new`] was given a task id this
    /// crate does not know.
    #[error("unknown task {task_id:?}; known tasks: {known:?}")]
    UnknownTask {
        /// The id that was asked for.
        task_id: String,
        /// Every id [`crate::tasks`] lists.
        known: &'static [&'static str],
    },
    /// [`crate::Env::render`] was asked for a camera the environment does not declare.
    #[error("unknown camera {camera:?}; this environment has {available:?}")]
    UnknownCamera {
        /// The camera that was asked for.
        camera: String,
        /// The cameras of [`crate::EnvSpec::cameras`].
        available: Vec<String>,
    },
    /// The action is of another kind than the action space accepts.
    #[error("wrong action kind: the action space takes {expected:?}, got {got:?}")]
    WrongActionKind {
        /// Kind of the action space.
        expected: ActionKind,
        /// Kind of the payload (`Discrete` payloads report `n = 0`).
        got: ActionKind,
    },
    /// The action has a different number of values than the action space has dimensions.
    #[error("wrong action dimension: expected {expected} values, got {got}")]
    WrongActionDimension {
        /// Dimensions of the action space.
        expected: usize,
        /// Values in the payload.
        got: usize,
    },
    /// An action value is NaN or infinite.
    #[error("action value {index} is not finite ({value})")]
    NonFiniteAction {
        /// Index of the value in [`corral_wire::teleop_to_worker::ActionPayload::values`].
        index: usize,
        /// The value.
        value: f64,
    },
    /// An action value lies outside the action space's bounds.
    #[error("action value {index} = {value} is outside [{low}, {high}]")]
    ActionOutOfBounds {
        /// Index of the value.
        index: usize,
        /// The value.
        value: f64,
        /// Lower bound of that dimension.
        low: f64,
        /// Upper bound of that dimension.
        high: f64,
    },
    /// A discrete action is not one of the `n` choices.
    #[error("discrete action {value} is out of range 0..{n}")]
    DiscreteOutOfRange {
        /// The choice that was sent.
        value: u32,
        /// Number of valid choices.
        n: u32,
    },
    /// The action space itself is malformed (bounds of different lengths, `low > high`, …).
    #[error("invalid action space: {reason}")]
    InvalidActionSpace {
        /// What is wrong with it.
        reason: String,
    },
    /// [`crate::Env::step`] was called after the episode terminated or was truncated; call
    /// [`crate::Env::reset`] first.
    #[error("episode is over after {steps} steps (terminated or truncated); reset the environment")]
    EpisodeOver {
        /// Steps taken in the finished episode.
        steps: u32,
    },
    /// The physics engine refused a model or produced a non-finite state. Should not happen with
    /// validated actions; the environment must be reset.
    #[error("physics: {reason}")]
    Physics {
        /// What went wrong.
        reason: String,
    },
    /// A scripted operator was given a skill that is not a number in `[0, 1]`.
    #[error("skill must be in [0, 1], got {skill}")]
    InvalidSkill {
        /// The skill that was given.
        skill: f64,
    },
    /// PNG encoding of a camera frame failed.
    #[error("encoding camera frame as PNG")]
    ImageEncoding(#[from] png::EncodingError),
    /// A camera cannot be rendered: non-finite pose, zero or oversized resolution, field of view
    /// outside `(0, π)`, bad clipping range, or a degenerate look-at.
    #[error("invalid camera: {reason}")]
    InvalidCamera {
        /// What is wrong with it.
        reason: String,
    },
    /// Raw mesh data is inconsistent (an index past the vertices, a wrong number of normals).
    #[error("invalid mesh: {reason}")]
    InvalidMesh {
        /// What is wrong with it.
        reason: String,
    },
    /// A frame's buffers do not match its size (e.g. depth requested from a colour-only frame).
    #[error("invalid frame: {reason}")]
    InvalidFrame {
        /// What is wrong with it.
        reason: String,
    },
    /// A robot declaration (`config/robots/<name>.toml`) or its URDF is malformed: the error
    /// names the file and the element (joint, link, key) at fault.
    #[error("{file}: {element}: {reason}")]
    Embodiment {
        /// The file, e.g. `config/robots/franka.urdf`.
        file: String,
        /// The element, e.g. `joint "panda_joint4"` or `ee_link`.
        element: String,
        /// What is wrong with it.
        reason: String,
    },
    /// No robot of this name is built in or registered.
    #[error("unknown embodiment {name:?}; known embodiments: {known:?}")]
    UnknownEmbodiment {
        /// The name asked for.
        name: String,
        /// Every embodiment known.
        known: Vec<String>,
    },
}
