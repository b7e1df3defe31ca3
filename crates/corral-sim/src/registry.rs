//! Which tasks exist, which robots each runs on, and how an environment is built from an
//! [`EnvConfig`].
//!
//! Arm tasks (`reach`, `push`, `lift`, `pick-place`, see [`crate::arm`]) also accept the suffix
//! `-joints` (e.g. `lift-joints`), which selects the embodiment's `joint_positions` action space
//! instead of its default end-effector deltas. The suffixed ids are not listed by [`tasks`]
//! (plans and `corral up` spread over the listed ones) and have no expert.

use crate::config::EnvConfig;
use crate::expert::Expert;
use crate::{
    CARTPOLE_BALANCE, Env, PENDULUM_SWINGUP, SimError, arm, cartpole, pendulum, unknown_task,
};

const TASKS: &[&str] = &[
    PENDULUM_SWINGUP,
    CARTPOLE_BALANCE,
    arm::REACH,
    arm::PUSH,
    arm::LIFT,
    arm::PICK_PLACE,
];

/// Every task id [`crate::build_env`] knows (arm tasks also take the `-joints` suffix).
pub fn tasks() -> &'static [&'static str] {
    TASKS
}

/// The embodiments `task_id` runs on, its default first; `None` for an unknown task.
pub fn embodiments_for(task_id: &str) -> Option<Vec<String>> {
    match task_id {
        PENDULUM_SWINGUP => Some(vec!["pendulum".to_owned()]),
        CARTPOLE_BALANCE => Some(vec!["cartpole".to_owned()]),
        _ => arm::embodiments_for(task_id),
    }
}

/// Builds the environment `config` describes (options already validated).
pub(crate) fn build(config: &EnvConfig) -> Result<Box<dyn Env>, SimError> {
    let supported =
        embodiments_for(&config.task_id).ok_or_else(|| unknown_task(&config.task_id))?;
    if !config.embodiment.is_empty() && !supported.contains(&config.embodiment) {
        return Err(SimError::UnsupportedEmbodiment {
            task_id: config.task_id.clone(),
            embodiment: config.embodiment.clone(),
            supported,
        });
    }
    match config.task_id.as_str() {
        PENDULUM_SWINGUP => Ok(Box::new(pendulum::Pendulum::new()?)),
        CARTPOLE_BALANCE => Ok(Box::new(cartpole::CartPole::new()?)),
        _ => arm::build(config),
    }
}

/// The competent controller for the task and robot `config` describes.
pub fn expert_for(config: &EnvConfig) -> Result<Box<dyn Expert>, SimError> {
    match config.task_id.as_str() {
        PENDULUM_SWINGUP | CARTPOLE_BALANCE => crate::scripted::classic_expert(&config.task_id),
        id if arm::TaskKind::parse(id).is_some() => arm::expert_for(config),
        _ => Err(unknown_task(&config.task_id)),
    }
}
