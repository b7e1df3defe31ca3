//! Success re-derived from the recorded state: whether an episode that claims success (its
//! `success` tag, its outcome or its last step's flag) shows, in its own recorded steps, the
//! state its task's success predicate needs. The thresholds are the simulator's
//! ([`corral_wire::tasks`]), so the rule is one.
//!
//! A step records the state *before* its action and the success flag *after* it, so the state
//! in which the simulator declared success is not in the episode: it follows the last recorded
//! step by one control step. The checks read the last recorded state and allow for that one
//! step of motion:
//!
//! * arm tasks: each distance threshold widened by [`GateConfig::success_tolerance_m`];
//! * pendulum swing-up: the hold spans `PENDULUM_HOLD_STEPS` post-step states, of which every
//!   one but the last is recorded (as the next step's state), so those are checked exactly;
//! * cart-pole balance: success is surviving `CARTPOLE_STEPS` steps inside the limits, and every
//!   recorded state after the first is a post-step state, so those are checked exactly.
//!
//! `corral dataset validate --replay` is the exact check: it re-simulates the episode and
//! compares the success flag of every step.

use corral_wire::record::{EpisodeMeta, EpisodeOutcome, ObjectState, Step};
use corral_wire::tasks::{self, base_task};

use crate::validate::GateConfig;

/// What re-deriving success found.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Rederived {
    /// The episode does not claim success, or its recorded state supports the claim.
    Consistent,
    /// The claim is contradicted; why, with the numbers.
    Contradicted(String),
    /// The check does not apply (an unknown task, a state the task needs is not recorded).
    NotApplicable(String),
}

/// Whether `meta` and `steps` claim success anywhere: the tag, the outcome or the last step.
pub(crate) fn claims_success(meta: &EpisodeMeta, steps: &[Step]) -> bool {
    meta.success
        || matches!(meta.outcome, EpisodeOutcome::Success)
        || steps.last().is_some_and(|s| s.success)
}

/// Re-derives the success an episode claims from its recorded state.
pub(crate) fn rederive(meta: &EpisodeMeta, steps: &[Step], config: &GateConfig) -> Rederived {
    if !claims_success(meta, steps) {
        return Rederived::Consistent;
    }
    let Some(last) = steps.last() else {
        return Rederived::Contradicted("success is claimed for an episode without steps".into());
    };
    let tol = config.success_tolerance_m;
    let task = base_task(&meta.task_id);
    match task {
        tasks::REACH => {
            let (Some(ee), Some(target)) = (last.state.ee_pose.as_ref(), object(last, "target"))
            else {
                return missing(task, "the end-effector pose and the `target` object");
            };
            let d = dist(&ee.position, &target.pose.position);
            within(
                d < tasks::REACH_RADIUS_M + tol,
                format!(
                    "the last recorded tool centre point is {d:.3} m from the target; reach \
                     needs {} m (+{tol} m for the last step's motion)",
                    tasks::REACH_RADIUS_M
                ),
            )
        }
        tasks::LIFT => {
            let Some(cube) = object(last, "cube") else {
                return missing(task, "the `cube` object");
            };
            let height = cube.pose.position[2] - tasks::CUBE_HALF_M;
            within(
                height > tasks::LIFT_HEIGHT_M - tol,
                format!(
                    "the cube's last recorded height above its resting height is {height:.3} m; \
                     lift needs {} m (−{tol} m for the last step's motion)",
                    tasks::LIFT_HEIGHT_M
                ),
            )
        }
        tasks::PUSH => {
            let (Some(block), Some(goal)) = (object(last, "block"), object(last, "goal")) else {
                return missing(task, "the `block` and `goal` objects");
            };
            let d = dist_xy(&block.pose.position, &goal.pose.position);
            let z = block.pose.position[2];
            let on_table = z > -tol && z < tasks::PUSH_MAX_Z_M + tol;
            within(
                d < tasks::PUSH_RADIUS_M + tol && on_table,
                format!(
                    "the block's last recorded position is {d:.3} m from the goal at height \
                     {z:.3} m; push needs {} m, on the table (below {} m), +{tol} m for the last \
                     step's motion",
                    tasks::PUSH_RADIUS_M,
                    tasks::PUSH_MAX_Z_M
                ),
            )
        }
        tasks::PICK_PLACE => {
            let (Some(cube), Some(coaster)) = (object(last, "cube"), object(last, "coaster"))
            else {
                return missing(task, "the `cube` and `coaster` objects");
            };
            let d = dist_xy(&cube.pose.position, &coaster.pose.position);
            let resting_z = tasks::COASTER_TOP_M + tasks::CUBE_HALF_M;
            let dz = (cube.pose.position[2] - resting_z).abs();
            let released_width = 2.0 * tasks::CUBE_HALF_M + tasks::RELEASE_CLEARANCE_M;
            // The gripper may still be opening during the last step: that much allowance too.
            let width = last.gripper.as_ref().map(|g| g.width_m);
            let released = width.is_none_or(|w| w > released_width - tol);
            within(
                d < tasks::COASTER_RADIUS_M + tol
                    && dz < tasks::PICK_PLACE_RESTING_TOLERANCE_M + tol
                    && released,
                format!(
                    "the cube's last recorded position is {d:.3} m from the coaster's centre and \
                     {dz:.3} m from resting on it, gripper width {}; pick-place needs {} m, {} \
                     m and wider than {released_width} m (each with {tol} m for the last step's \
                     motion)",
                    width.map_or("not recorded".to_owned(), |w| format!("{w:.3} m")),
                    tasks::COASTER_RADIUS_M,
                    tasks::PICK_PLACE_RESTING_TOLERANCE_M,
                ),
            )
        }
        tasks::PENDULUM_SWINGUP => {
            let hold = tasks::PENDULUM_HOLD_STEPS as usize;
            if steps.len() < hold {
                return Rederived::Contradicted(format!(
                    "{} steps, but the pendulum must be held upright for {hold}",
                    steps.len()
                ));
            }
            // Steps len−hold+1 .. len−1 record the post-step states of the hold but its last.
            let first = (steps.len() + 1).saturating_sub(hold).max(1);
            for (i, step) in steps.iter().enumerate().skip(first) {
                let (Some(&theta), Some(&theta_dot)) = (
                    step.state.joint_positions.first(),
                    step.state.joint_velocities.first(),
                ) else {
                    return missing(task, "the hinge angle and speed");
                };
                if !(theta.abs() < tasks::PENDULUM_UPRIGHT_ANGLE
                    && theta_dot.abs() < tasks::PENDULUM_UPRIGHT_SPEED)
                {
                    return Rederived::Contradicted(format!(
                        "steps[{i}] records θ = {theta:.4} rad, θ̇ = {theta_dot:.4} rad/s inside \
                         the final hold; upright needs |θ| < {} and |θ̇| < {} for {hold} \
                         consecutive steps",
                        tasks::PENDULUM_UPRIGHT_ANGLE,
                        tasks::PENDULUM_UPRIGHT_SPEED
                    ));
                }
            }
            Rederived::Consistent
        }
        tasks::CARTPOLE_BALANCE => {
            let needed = tasks::CARTPOLE_STEPS as usize;
            if steps.len() < needed {
                return Rederived::Contradicted(format!(
                    "{} steps, but balancing succeeds only after {needed}",
                    steps.len()
                ));
            }
            for (i, step) in steps.iter().enumerate().skip(1) {
                let (Some(&x), Some(&theta)) = (
                    step.state.joint_positions.first(),
                    step.state.joint_positions.get(1),
                ) else {
                    return missing(task, "the cart position and pole angle");
                };
                if !(x.abs() <= tasks::CARTPOLE_X_LIMIT
                    && theta.abs() <= tasks::CARTPOLE_THETA_LIMIT)
                {
                    return Rederived::Contradicted(format!(
                        "steps[{i}] records the cart at {x:.3} m and the pole at {theta:.3} rad: \
                         past the limits (±{} m, ±{:.4} rad), where the episode ends in failure",
                        tasks::CARTPOLE_X_LIMIT,
                        tasks::CARTPOLE_THETA_LIMIT
                    ));
                }
            }
            Rederived::Consistent
        }
        other => Rederived::NotApplicable(format!(
            "success re-derivation: no success predicate is known for task {other:?}"
        )),
    }
}

fn within(ok: bool, why: String) -> Rederived {
    if ok {
        Rederived::Consistent
    } else {
        Rederived::Contradicted(format!("success is claimed, but {why}"))
    }
}

fn missing(task: &str, what: &str) -> Rederived {
    Rederived::NotApplicable(format!(
        "success re-derivation: the last step does not record {what} that task {task} needs"
    ))
}

fn object<'a>(step: &'a Step, name: &str) -> Option<&'a ObjectState> {
    step.objects.iter().find(|o| o.name == name)
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn dist_xy(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}
