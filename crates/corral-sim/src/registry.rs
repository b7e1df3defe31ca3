//! Which tasks exist, which robots each runs on, and how an environment is built from an
//! [`EnvConfig`].

use crate::config::EnvConfig;
use crate::expert::Expert;
use crate::{CARTPOLE_BALANCE, Env, PENDULUM_SWINGUP, SimError, cartpole, pendulum, unknown_task};

const TASKS: &[&str] = &[PENDULUM_SWINGUP, CARTPOLE_BALANCE];

/// Every task id [`crate::build_env`] knows.
pub fn tasks() -> &'static [&'static str] {
    TASKS
}

/// The embodiments `task_id` runs on, its default first; `None` for an unknown task.
pub fn embodiments_for(task_id: &str) -> Option<Vec<String>> {
    match task_id {
        PENDULUM_SWINGUP => Some(vec!["pendulum".to_owned()]),
        CARTPOLE_BALANCE => Some(vec!["cartpole".to_owned()]),
        _ => None,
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
        _ => Err(unknown_task(&config.task_id)),
    }
}

/// The competent controller for the task and robot `config` describes.
pub fn expert_for(config: &EnvConfig) -> Result<Box<dyn Expert>, SimError> {
    match config.task_id.as_str() {
        PENDULUM_SWINGUP | CARTPOLE_BALANCE => crate::scripted::classic_expert(&config.task_id),
        _ => Err(unknown_task(&config.task_id)),
    }
}
