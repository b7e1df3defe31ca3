//! The one error type of the in-process stack.

use std::error::Error as StdError;
use std::sync::Arc;

/// What can go wrong starting, running or stopping the stack, or resolving what it collects.
#[derive(Debug, thiserror::Error)]
pub enum StackError {
    /// No free loopback port for the router.
    #[error("while choosing a loopback port: {0}")]
    Port(#[source] std::io::Error),
    /// The router did not start.
    #[error("while starting the router on {endpoint}")]
    Router {
        /// Its endpoint.
        endpoint: String,
        /// Why (boxed: a bus error is large).
        #[source]
        source: Box<corral_bus::BusError>,
    },
    /// The run's keys could not be made (no OS randomness).
    #[error("while making keys: {0}")]
    Keys(#[source] getrandom::Error),
    /// A role returned an error before it was stopped; every other role was stopped.
    #[error("the {role} failed; stopped everything")]
    RoleFailed {
        /// `archiver`, `coordinator` or `worker <id>`.
        role: String,
        /// The role's own error (shared: every caller that asks gets the same one).
        #[source]
        source: Arc<dyn StdError + Send + Sync>,
    },
    /// A role ended on its own before it was stopped; every other role was stopped.
    #[error("the {role} stopped before collection ended; stopped everything")]
    RoleEnded {
        /// The role.
        role: String,
    },
    /// A role's task panicked; every other role was stopped.
    #[error("the {role} task failed; stopped everything")]
    RoleTask {
        /// The role.
        role: String,
        /// The panic.
        #[source]
        source: Arc<tokio::task::JoinError>,
    },
    /// Waiting for the roles took longer than allowed.
    #[error("timed out after {secs} s waiting for {what}")]
    Timeout {
        /// What was awaited.
        what: String,
        /// The limit, seconds.
        secs: u64,
    },
    /// No such task.
    #[error("unknown task `{task}`; known: {known}")]
    UnknownTask {
        /// The name given.
        task: String,
        /// The simulator's tasks, comma-separated.
        known: String,
    },
    /// The task does not run on that embodiment.
    #[error("task `{task}` does not run on `{embodiment}`; it runs on {supported}")]
    UnsupportedEmbodiment {
        /// The task.
        task: String,
        /// The embodiment given.
        embodiment: String,
        /// The task's embodiments, comma-separated.
        supported: String,
    },
    /// Nothing to collect.
    #[error("no task to collect")]
    NoTask,
    /// A task's environment could not be built.
    #[error("task `{task}` on `{embodiment}`")]
    Env {
        /// The task.
        task: String,
        /// The embodiment.
        embodiment: String,
        /// Why (boxed: a simulator error is large).
        #[source]
        source: Box<corral_sim::SimError>,
    },
    /// An operator profile could not be parsed.
    #[error("--profiles: unknown {what} `{value}` in `{spec}` ({known})")]
    Profile {
        /// `proficiency` or `style`.
        what: &'static str,
        /// The unknown word.
        value: String,
        /// The whole profile given.
        spec: String,
        /// The words known.
        known: &'static str,
    },
}

impl StackError {
    /// A copy of a role's failure (the only errors the stack records and hands out more than
    /// once); `None` for the others.
    pub(crate) fn role_copy(&self) -> Option<StackError> {
        match self {
            StackError::RoleFailed { role, source } => Some(StackError::RoleFailed {
                role: role.clone(),
                source: Arc::clone(source),
            }),
            StackError::RoleEnded { role } => Some(StackError::RoleEnded { role: role.clone() }),
            StackError::RoleTask { role, source } => Some(StackError::RoleTask {
                role: role.clone(),
                source: Arc::clone(source),
            }),
            _ => None,
        }
    }
}
