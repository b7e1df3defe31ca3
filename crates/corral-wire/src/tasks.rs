//! What success means for each built-in task: the thresholds the simulator decides success
//! with, in one place, so that the dataset's gate can re-derive a success label from the
//! recorded state with the same numbers (`corral_dataset::success`).
//!
//! Arm tasks (`reach`, `push`, `lift`, `pick-place`, each also with the `-joints` suffix):
//! distances in metres, in the world frame of the recorded poses (the table top is `z = 0`).
//! Classic tasks: the recorded joint state, one value per joint.

/// Task ids of the built-in tasks (arm tasks also with [`JOINTS_SUFFIX`]).
pub const REACH: &str = "reach";
/// See [`REACH`].
pub const PUSH: &str = "push";
/// See [`REACH`].
pub const LIFT: &str = "lift";
/// See [`REACH`].
pub const PICK_PLACE: &str = "pick-place";
/// See [`REACH`].
pub const PENDULUM_SWINGUP: &str = "pendulum-swingup";
/// See [`REACH`].
pub const CARTPOLE_BALANCE: &str = "cartpole-balance";
/// Suffix of an arm task driven in joint positions instead of end-effector deltas.
pub const JOINTS_SUFFIX: &str = "-joints";

/// Reach: the tool centre point within this distance of the `target` object's position.
pub const REACH_RADIUS_M: f64 = 0.05;
/// Lift: the `cube` this far above its resting height ([`CUBE_HALF_M`] above the table).
pub const LIFT_HEIGHT_M: f64 = 0.04;
/// Push: the `block` within this horizontal distance of the `goal` object ...
pub const PUSH_RADIUS_M: f64 = 0.05;
/// ... with its centre above the table and below this height (not lifted, not fallen off).
pub const PUSH_MAX_Z_M: f64 = 0.05;
/// Pick-place: the `cube` within this horizontal distance of the `coaster`'s centre ...
pub const COASTER_RADIUS_M: f64 = 0.05;
/// ... resting on it: its centre within [`PICK_PLACE_RESTING_TOLERANCE_M`] of
/// `COASTER_TOP_M + CUBE_HALF_M` ...
pub const COASTER_TOP_M: f64 = 0.006;
/// See [`COASTER_TOP_M`].
pub const PICK_PLACE_RESTING_TOLERANCE_M: f64 = 0.01;
/// ... and released: the gripper opened wider than the cube by this much (and, in the
/// simulator only, no finger touching it and the cube at rest, which the recording does not
/// carry).
pub const RELEASE_CLEARANCE_M: f64 = 0.004;
/// Half side of the lift and pick-place cube.
pub const CUBE_HALF_M: f64 = 0.02;

/// Pendulum swing-up: `|θ|` below this (rad) ...
pub const PENDULUM_UPRIGHT_ANGLE: f64 = 0.1;
/// ... and `|θ̇|` below this (rad/s) ...
pub const PENDULUM_UPRIGHT_SPEED: f64 = 1.0;
/// ... for this many consecutive steps.
pub const PENDULUM_HOLD_STEPS: u32 = 20;

/// Cart-pole balance: success is surviving this many steps ...
pub const CARTPOLE_STEPS: u32 = 500;
/// ... with the cart within `±` this (m) ...
pub const CARTPOLE_X_LIMIT: f64 = 2.4;
/// ... and the pole within `±` this (rad, 12°).
pub const CARTPOLE_THETA_LIMIT: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;

/// The built-in task an id names, without the [`JOINTS_SUFFIX`].
pub fn base_task(task_id: &str) -> &str {
    task_id.strip_suffix(JOINTS_SUFFIX).unwrap_or(task_id)
}
